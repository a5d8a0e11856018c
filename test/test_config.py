"""One source of truth: config/hopper.yaml, the dataclass defaults and the README agree."""
import subprocess
import sys
from pathlib import Path

from hopper_control.params import ControllerParams
from hopper_sim.model.params import SimParams, load_params_file, nest_dotted
from hopper_sim.run.scenario import load_params

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "config" / "hopper.yaml"


def test_params_file_holds_exactly_the_defaults():
    sim, ctl = load_params(CONFIG)
    assert sim == SimParams()
    assert ctl == ControllerParams()


def test_params_file_names_every_parameter():
    # a parameter missing from the file would silently take the code's default
    sim_names = set(load_params_file(CONFIG, "sim"))
    for _group, cls in SimParams.GROUPS.items():
        for name, *_ in cls.describe():
            assert name in sim_names, name
    ctl = nest_dotted(load_params_file(CONFIG, "controller"))["control"]
    assert set(ctl) == set(ControllerParams().as_dict())


def test_params_file_safety_groups_hold_the_defaults():
    from hopper_control.safety import SafetyParams, SetpointLimits
    shared = nest_dotted(load_params_file(CONFIG, "sim"))
    ctl = nest_dotted(load_params_file(CONFIG, "controller"))
    assert SafetyParams.from_mapping(shared["safety"]) == SafetyParams()
    assert set(shared["safety"]) == set(SafetyParams().as_dict())
    assert ctl["safety"] == shared["safety"]            # one group, both nodes
    assert SetpointLimits.from_mapping(ctl["limits"]) == SetpointLimits()
    assert set(ctl["limits"]) == set(SetpointLimits().as_dict())


def test_readme_parameter_table_is_current():
    rc = subprocess.run([sys.executable, str(ROOT / "tools" / "param_table.py"), "--check"])
    assert rc.returncode == 0, "README parameter table is stale: run tools/param_table.py"
