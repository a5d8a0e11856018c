"""The ``hopper`` command line's one error path (hopper_sim.app.errors), driven through user
mistakes: each is one stderr line ``hopper <cmd>: ...`` naming the bad item, exit 2, no
traceback, and nothing written (the mistake is found before any work).  Plus the other
exits: an internal error (3, traceback logged), Ctrl-C (130, the bag closed readable).
"""
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from hopper_sim.app import cli
from hopper_sim.app.errors import EXIT_INTERNAL, EXIT_INTERRUPTED, EXIT_USAGE
from hopper_sim.run import runner
from hopper_sim.run.scenario import load

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    """A 3 s fig2 bag (t = 0 .. 2.999 s) for the analysis mistakes."""
    sc = load("fig2")
    sc.duration = 3.0
    path = tmp_path_factory.mktemp("bags") / "fig2"
    runner.write_bag(runner.run(sc), path)
    return path


def _files(*dirs: Path) -> set[Path]:
    return {p for d in dirs for p in d.rglob("*")}


def _call(argv: list[str], capsys) -> tuple[int, str]:
    try:
        rc = cli.main(argv)
    except SystemExit as exc:        # argparse's own exits go through Parser.error
        rc = exc.code
    return rc, capsys.readouterr().err


# (argv with {bag} = the fixture bag, {dir} = the test's empty working directory,
#  {file} = a plain file in it; the text the first stderr line must contain)
MISTAKES = [
    # --- hopper run: durations
    ("run fig10 --duration 1e9", "--duration 1e+09"),
    ("run fig10 --duration -1", "--duration -1"),
    ("run fig10 --duration 0", "--duration 0"),
    ("run fig10 --duration nan", "--duration nan"),
    ("run fig10 --duration inf", "--duration inf"),
    ("run fig10 --duration abc", "--duration"),
    # --- paths
    ("run fig10 --bag {bag}", "already exists"),
    ("run fig10 --analyze", "--analyze needs --bag"),
    ("run fig10 --bag /proc/no/such/bag", "/proc"),
    ("run fig10 --bag {file}/bag", "is a file"),
    # --- --set
    ("run fig10 --set control.K1", "--set control.K1"),
    ("run fig10 --set =3", "--set =3"),
    ("run fig10 --set control.K1=", "control.K1"),
    ("run fig10 --set control.K1=banana", "control.K1"),
    ("run fig10 --set control.K1=0x10", "control.K1"),
    ("run fig10 --set control.K1=1_0", "control.K1"),
    ("run fig10 --set control.K1=[1", "control.K1"),
    ("run fig10 --set control.K1=[1,2]", "control.K1"),
    ("run fig10 --set control.K=0.2", "did you mean control.K"),
    ("run fig10 --set cntrol.K1=0.2", "cntrol.K1 (did you mean control.K1"),
    ("run fig10 --set control.K1=-3", "control.K1"),
    ("run fig10 --set model.M1=0", "model.M1"),
    ("run fig10 --set control.method=7", "control.method"),
    ("run fig10 --set actuator.chi_min=0.5", "actuator.chi_min"),
    # --- scenarios
    ("run fg10", "fg10: no such file, and no scenario of that name (scenarios: fig10"),
    ("run {dir}/missing.yaml", "missing.yaml"),
    ("run {dir}/syntax.yaml", "syntax.yaml:3:"),
    ("run {dir}/badfield.yaml", "badfield.yaml:4: scenario.schedule.0.sped"),
    ("run {dir}/hexnumber.yaml", "hexnumber.yaml:4: scenario.set.control.K1"),
    # --- argparse
    ("run fig10 --durations 3", "unknown option --durations (did you mean --duration"),
    ("run fig10 --storage zip", "--storage"),
    ("run", "scenario"),
    ("run fig10 fig11", "fig11"),
    ("rn fig10", "unknown command rn (did you mean run"),
    ("", "command"),
    ("run fig10 --quiet=yes", "--quiet"),
    # --- hopper bench
    ("bench --duration -1", "--duration -1"),
    ("bench --duration 1e9", "--duration 1e+09"),
    ("bench --ros --duration 5", "--duration does not apply to --ros"),
    ("bench --batch --duration 5", "--duration does not apply to --batch"),
    ("bench --ros --batch", "--ros and --batch"),
    # --- hopper analyze / compare
    ("analyze {dir}/nothere", "no such bag"),
    ("analyze {dir}", "no"),
    ("analyze {bag} --animate --window 50:60", "--window 50:60: outside the bag"),
    ("analyze {bag} --window 1:2", "--window 1:2"),
    ("analyze {bag} --animate --window 5:1", "--window 5:1"),
    ("analyze {bag} --animate --window a:b", "--window a:b"),
    ("analyze {bag} --animate --window 3", "--window 3"),
    ("analyze {bag} --figures fig99", "fig99"),
    ("analyze {bag} --animate --fps 0", "--fps 0"),
    ("analyze {bag} --fps 10", "--fps 10"),
    ("analyze {bag} --out {file}", "--out"),
    ("analyze {bag} --params fg10", "fg10"),
    ("compare {bag} {dir}/nothere", "no such bag"),
    ("compare {bag} {bag} --labels one", "--labels one"),
    # --- hopper bag-repair
    ("bag-repair {dir}/nothere", "no such bag"),
    ("bag-repair {bag} --out {bag}", "--out"),
    # --- hopper stability
    ("stability fig13 --sweep control.K1=a:b:3", "--sweep control.K1=a:b:3"),
    ("stability fig13 --sweep control.K1=0.1:0.2:1", "COUNT"),
    ("stability fig13 --sweep control.Kx=0.1:0.2:3", "control.Kx"),
    ("stability fig13 --sweep nonsense", "--sweep nonsense"),
    ("stability fig13 --json {dir}", "--json"),
    ("stability fig13 --mark a=1", "--mark a=1"),
    ("stability fg13", "fig13"),
    ("stability fig13 --set control.K=1", "control.K"),
    # --- hopper sweep (its own checks, through the same path)
    ("sweep {dir}/nothere.yaml", "--out"),
    ("sweep {dir}/nothere.yaml --out {dir}/s", "nothere.yaml"),
    ("sweep {dir}/nothere.yaml --out {dir}/s --workers 0", "--workers"),
    # --- hopper launch (no node may start)
    ("launch fig10 --bag {bag}", "already exists"),
    ("launch fig10 --bag {dir}/b --domain-id 999", "--domain-id 999"),
    ("launch fig10 --bag {dir}/b --timeout -5", "--timeout -5"),
    ("launch fig10 --bag {dir}/b --rt-priority 200", "--rt-priority 200"),
    ("launch fig10 --bag {dir}/b --duration -1", "--duration -1"),
    ("launch fig10 --bag {dir}/b --set control.K=1", "control.K"),
    ("launch fg10 --bag {dir}/b", "fg10"),
    # (a launch without --bag is a run without a recorder: not a mistake)
    ("launch fig10 --interactive", "--interactive"),
    ("launch --namespace 1x", "--namespace"),
    ("launch --set control.K1=0.3", "--set needs a scenario"),
    ("launch --analyze", "--analyze needs --bag"),
    ("launch fig10 --bag {dir}/b --mode fast", "--mode"),
    ("launch fig10 --bag {dir}/b --log-dir {file}", "--log-dir"),
]


def _scenario_files(d: Path) -> None:
    (d / "syntax.yaml").write_text("scenario:\n  duration: 5\n  set: {control.K1: [0.2\n")
    (d / "badfield.yaml").write_text(textwrap.dedent("""\
        scenario:
          duration: 5
          schedule:
            - {t: 1.0, sped: 0.5}
        """))
    (d / "hexnumber.yaml").write_text(textwrap.dedent("""\
        scenario:
          duration: 5
          set:
            control.K1: 0x10
        """))
    (d / "plain.txt").write_text("a file, not a directory\n")


@pytest.mark.parametrize("argv,names", MISTAKES, ids=[m[0] for m in MISTAKES])
def test_mistake_is_one_line_and_exit_2(argv, names, bag, tmp_path, monkeypatch, capsys):
    assert len(MISTAKES) >= 40
    _scenario_files(tmp_path)
    monkeypatch.chdir(tmp_path)
    before = _files(tmp_path, bag.parent)
    subst = {"{bag}": str(bag), "{dir}": str(tmp_path), "{file}": str(tmp_path / "plain.txt")}
    args = argv.split()
    for key, value in subst.items():
        args = [a.replace(key, value) for a in args]
    rc, err = _call(args, capsys)
    assert rc == EXIT_USAGE, err
    assert "Traceback" not in err
    first = err.splitlines()[0] if err else ""
    commands = cli.build_parser()._subparsers._group_actions[0].choices
    prefix = f"hopper {args[0]}:" if args and args[0] in commands else "hopper:"
    assert first.startswith(prefix), first
    assert names in first, first
    assert _files(tmp_path, bag.parent) == before, "a mistake caught up front wrote files"


@pytest.mark.parametrize("argv,names", [
    (["run", "fig10", "--duration", "1e9"], "--duration"),
    (["run", "fig10", "--set", "control.K1"], "--set control.K1"),
    (["rn", "fig10"], "did you mean run"),
])
def test_mistakes_through_the_entry_point(argv, names, tmp_path):
    """The real process: the exit status and stderr the shell sees."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.run([sys.executable, "-m", "hopper_sim.app.cli", *argv], cwd=tmp_path,
                       env=env, capture_output=True, text=True, timeout=120)
    assert p.returncode == EXIT_USAGE and "Traceback" not in p.stderr
    assert p.stderr.startswith("hopper") and names in p.stderr.splitlines()[0], p.stderr
    assert list(tmp_path.iterdir()) == []


def test_set_error_blames_the_command_line_not_the_scenario_file(capsys):
    rc, err = _call(["run", "fig10", "--set", "control.K1=banana"], capsys)
    assert rc == EXIT_USAGE and "--set" in err and "fig10.yaml" not in err


def test_numbers_are_decimal_with_exponents(tmp_path, capsys):
    """1e-3, 1e6 and 0.5e0 are numbers on the command line and in files."""
    from hopper_sim.app.args import parse_sets
    assert parse_sets(["control.K1=1e-3", "model.K_G=1e4", "control.K2=0.5e0"]) == {
        "control.K1": 1e-3, "model.K_G": 1e4, "control.K2": 0.5}
    sc = load("fig2", parse_sets(["control.K1=1e-3", "integrator.max_energy=1e6"]))
    assert sc.control.K1 == 1e-3 and sc.sim.integrator.max_energy == 1e6
    f = tmp_path / "exp.yaml"
    f.write_text("scenario:\n  duration: 2e0\n  set: {control.K1: 2.5e-1}\n")
    sc = load(f)
    assert sc.duration == 2.0 and sc.control.K1 == 0.25
    # YAML 1.1's other spellings stay strings, refused by the parameter groups
    assert parse_sets(["control.descent=passive", "x=0x10", "y=1_0", "z=010"]) == {
        "control.descent": "passive", "x": "0x10", "y": "1_0", "z": 10}


def test_internal_error_is_logged_not_shown(tmp_path, monkeypatch, capsys):
    def broken(*a, **k):
        raise ZeroDivisionError("a bug")
    monkeypatch.setattr(runner, "stream", broken)
    monkeypatch.setenv("HOPPER_LOG_DIR", str(tmp_path / "logs"))
    rc, err = _call(["run", "fig2", "--quiet"], capsys)
    assert rc == EXIT_INTERNAL and "Traceback" not in err and len(err.splitlines()) == 1
    assert err.startswith("hopper run: internal error: ZeroDivisionError: a bug")
    logs = list((tmp_path / "logs").iterdir())
    assert len(logs) == 1 and str(logs[0]) in err
    assert "Traceback" in logs[0].read_text() and "a bug" in logs[0].read_text()
    with pytest.raises(ZeroDivisionError):
        cli.main(["--debug", "run", "fig2", "--quiet"])
    with pytest.raises(ZeroDivisionError):
        cli.main(["run", "fig2", "--quiet", "--debug"])


def _interrupt(args: list[str], cwd: Path, ready) -> subprocess.CompletedProcess:
    """Start ``hopper ARGS``, SIGINT it once ``ready(stdout so far)``; its exit and output."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    stdout = cwd / "stdout.txt"
    with stdout.open("w") as fh:
        p = subprocess.Popen([sys.executable, "-m", "hopper_sim.app.cli", *args], cwd=cwd,
                             env=env, stdout=fh, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not ready(stdout.read_text()) and p.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert p.poll() is None, p.communicate()
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    return subprocess.CompletedProcess(p.args, p.returncode, stdout.read_text(), err)


def test_ctrl_c_closes_the_bag_readable(tmp_path):
    from rosbags.rosbag2 import Reader

    from hopper_sim.run import wire
    from hopper_sim.run.bag import read_messages
    bag = tmp_path / "long"
    # the bag's storage file appears when the writer opens: the run is under way
    p = _interrupt(["run", "fig10", "--duration", "3600", "--bag", str(bag)], tmp_path,
                   lambda out: any(bag.glob("*.mcap")))
    assert p.returncode == EXIT_INTERRUPTED, p.stderr
    assert "Traceback" not in p.stderr
    assert p.stderr.startswith("hopper run: interrupted at t = "), p.stderr
    with Reader(bag) as r:           # metadata.yaml written, index complete
        count = r.message_count
    per_topic: dict[str, int] = {}
    for topic, _t, _m in read_messages(bag):
        per_topic[topic] = per_topic.get(topic, 0) + 1
    assert sum(per_topic.values()) == count
    # whole ticks only: every per-tick topic the same number of times
    per_tick = [c.topic for c in wire.STATE + wire.CONTROLLER]
    assert len({per_topic.get(t, 0) for t in per_tick}) == 1, per_topic


def test_ctrl_c_without_a_bag(tmp_path):
    p = _interrupt(["run", "fig10", "--duration", "3600"], tmp_path,
                   lambda out: "running fig10" in out)
    assert p.returncode == EXIT_INTERRUPTED and "Traceback" not in p.stderr
    assert p.stderr.splitlines()[0] == "hopper run: interrupted", p.stderr


class _Terminal:
    """A stream that says it is a terminal and keeps what is written to it."""

    def __init__(self) -> None:
        self.text = ""

    def isatty(self) -> bool:
        return True

    def write(self, s: str) -> int:
        self.text += s
        return len(s)

    def flush(self) -> None:
        pass


def test_progress_bar_only_on_a_terminal(monkeypatch, capsys):
    import io

    from hopper_sim.app import progress
    monkeypatch.setattr(progress, "SHOW_AFTER_S", 0.0)   # the ~2 s grace, not waited for here
    tty = _Terminal()
    with progress.bar(20.0, "hopper run fig10", "s", stream=tty) as b:
        b.update(10.0)
        b.refresh()              # tqdm redraws at most every 0.1 s by itself
    assert "hopper run fig10" in tty.text and "10/20 s" in tty.text and "<" in tty.text  # ETA
    piped = io.StringIO()
    with progress.bar(20.0, "hopper run fig10", "s", stream=piped) as b:
        b.update(10.0)
    assert piped.getvalue() == ""
    quiet = _Terminal()
    with progress.bar(20.0, "x", "s", quiet=True, stream=quiet) as b:
        b.update(10.0)
    assert quiet.text == ""
    # a run under pytest writes to a pipe: no bar among its output
    assert cli.main(["run", "fig2", "--duration", "1"]) == 0
    assert "%|" not in capsys.readouterr().err
