"""Scenario files, `hopper run` end to end, and errors that name line and field."""
import textwrap

import pytest

from hopper_sim.app import cli
from hopper_sim.model import conventions as cv
from hopper_sim.run.bag import read_messages
from hopper_sim.run.scenario import ScenarioError, load


def write(tmp_path, text, name="s.yaml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def test_every_shipped_scenario_loads():
    for name in ("fig2", "fig5", "fig6", "fig7", "fig10", "fig11", "fig12", "fig13"):
        sc = load(name)
        assert sc.duration > 0 and sc.description


@pytest.mark.parametrize("body,line,field", [
    ("""\
     scenario:
       duration: 5
       schedule:
         - {t: 1.0, sped: 0.5}
     """, 4, "sped"),
    ("""\
     scenario:
       duration: 5
       set:
         control.K1: -3.0
     """, 4, "control.K1"),
    ("""\
     scenario:
       duration: 5
       initial:
         theta9: 0.1
     """, 4, "theta9"),
    ("""\
     scenario:
       duration: 5
       schedule:
         - {t: 2.0, speed: 0.5}
         - {t: 1.0, speed: 0.2}
     """, 5, "t"),
    ("""\
     scenario:
       duration: -1
     """, 2, "duration"),
    ("""\
     scenario:
       duration: 5
       schedule:
         - {t: 1.0, method: 7}
     """, 4, "method"),
])
def test_bad_scenario_names_line_and_field(tmp_path, body, line, field):
    p = write(tmp_path, body)
    with pytest.raises(ScenarioError) as exc:
        load(p)
    msg = str(exc.value)
    assert f"{p}:{line}:" in msg and field in msg


def test_params_file_errors_name_the_field(tmp_path):
    p = write(tmp_path, """\
        /**:
          ros__parameters:
            model: {M1: -1.0}
        """)
    with pytest.raises(ScenarioError, match="model.M1"):
        load(p)


def test_run_writes_a_bag_with_every_topic(tmp_path, capsys):
    bag = tmp_path / "bag"
    rc = cli.main(["run", "fig10", "--duration", "1.5", "--bag", str(bag),
                   "--set", "control.K1=0.25"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "hops" in out and "real time" in out
    counts = {}
    for topic, _t_ns, _ in read_messages(bag):
        counts[topic] = counts.get(topic, 0) + 1
    n = 1500
    for topic in (cv.TOPIC_JOINT_STATES, cv.TOPIC_ODOM, cv.TOPIC_CONTACT, cv.TOPIC_FOOT,
                  cv.TOPIC_FOOT_WRENCH, cv.TOPIC_COMMAND, cv.TOPIC_CONTROLLER_PHASE):
        assert counts[cv.resolve(topic)] == n, topic   # the root namespace's names
    # initial setpoints at t = 0 plus the schedule's speed step at t = 1
    assert counts[cv.resolve(cv.TOPIC_CMD_VEL)] == 2
    assert counts[cv.resolve(cv.TOPIC_DESIRED_HEIGHT)] == 1


def test_run_open_loop_placeholder_and_bad_set(tmp_path, capsys):
    assert cli.main(["run", "fig2", "--duration", "0.5", "--open-loop", "--quiet"]) == 0
    assert cli.main(["run", "fig2", "--set", "control.K1=banana"]) == 2
    assert "control.K1" in capsys.readouterr().err
    assert cli.main(["run", "no_such_scenario"]) == 2


def test_run_then_analyze(tmp_path, capsys):
    bag = tmp_path / "bag"
    assert cli.main(["run", "fig2", "--duration", "2", "--bag", str(bag), "--analyze",
                     "--quiet"]) == 0
    out = tmp_path / "bag_analysis"
    assert (out / "index.html").exists() and (out / "vertical.png").stat().st_size > 10_000
    assert cli.main(["run", "fig2", "--duration", "1", "--analyze", "--quiet"]) == 2
