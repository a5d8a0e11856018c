"""launch/hopper.launch.py, checked without `launch`: parsed with ast only.

Every ``executable=`` must be a console script setup.py declares, every file the
launch file points into share/hopper_sim must exist in the source tree and be
installed there by setup.py's data_files, and the launch arguments must be
the documented ones.
"""
import ast
from glob import glob
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LAUNCH = ROOT / 'launch' / 'hopper.launch.py'
PACKAGE = 'hopper_sim'


def _setup_tree():
    return ast.parse((ROOT / 'setup.py').read_text())


def _eval(node, env):
    """The few expressions setup.py uses: str constants, PACKAGE, +, lists, _files(glob)."""
    if isinstance(node, ast.Constant):
        return node.value
    if isinstance(node, ast.Name):
        return env[node.id]
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add):
        return _eval(node.left, env) + _eval(node.right, env)
    if isinstance(node, (ast.List, ast.Tuple)):
        return [_eval(e, env) for e in node.elts]
    if isinstance(node, ast.Call) and getattr(node.func, 'id', None) == '_files':
        return sorted(glob(_eval(node.args[0], env), root_dir=ROOT))
    raise AssertionError(f'setup.py: cannot evaluate {ast.dump(node)}')


def _setup_call():
    return next(n for n in ast.walk(_setup_tree()) if isinstance(n, ast.Call)
                and getattr(n.func, 'id', None) == 'setup')


def _kwarg(call, name):
    return next(k.value for k in call.keywords if k.arg == name)


def installed_files():
    """share-relative path -> source path, for every data_files entry."""
    env = {'PACKAGE': PACKAGE}
    out = {}
    for dest, files in _eval(_kwarg(_setup_call(), 'data_files'), env):
        for f in files:
            out[f'{dest}/{Path(f).name}'] = f
    return out


def console_scripts():
    entry = _kwarg(_setup_call(), 'entry_points')
    scripts = _eval(next(v for k, v in zip(entry.keys, entry.values)
                         if _eval(k, {}) == 'console_scripts'), {})
    return {s.split('=')[0].strip(): s.split('=')[1].strip() for s in scripts}


def launch_tree():
    return ast.parse(LAUNCH.read_text())


def calls(tree, name):
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call)
            and (getattr(n.func, 'id', None) == name or getattr(n.func, 'attr', None) == name)]


def test_executables_are_console_scripts():
    scripts = console_scripts()
    nodes = calls(launch_tree(), 'Node')
    assert len(nodes) == 4
    for node in nodes:
        kw = {k.arg: k.value for k in node.keywords}
        assert _eval(kw['package'], {}) == PACKAGE
        exe = _eval(kw['executable'], {})
        assert exe in scripts, f'{exe}: not a console script of setup.py ({sorted(scripts)})'
        module, _, func = scripts[exe].partition(':')
        path = ROOT / (module.replace('.', '/') + '.py')
        assert path.exists(), f'{exe} -> {scripts[exe]}: {path} missing'
        assert f'def {func}(' in path.read_text(), f'{path} has no {func}()'
    assert {_eval({k.arg: k.value for k in n.keywords}['executable'], {}) for n in nodes} == \
        {'sim', 'controller', 'teleop', 'record'}


def test_referenced_files_are_installed():
    tree = launch_tree()
    installed = installed_files()
    shares = calls(tree, 'get_package_share_directory')
    assert shares and all(_eval(c.args[0], {}) == PACKAGE for c in shares)
    joins = [c for c in calls(tree, 'join') if isinstance(c.args[0], ast.Name)
             and c.args[0].id == 'share']
    assert joins, 'the launch file should point into share/hopper_sim'
    for join in joins:
        rel = '/'.join(_eval(a, {}) for a in join.args[1:])
        assert (ROOT / rel).exists(), f'{rel}: not in the source tree'
        assert f'share/{PACKAGE}/{rel}' in installed, f'{rel}: not installed by data_files'
    # the launch file itself is installed too
    assert f'share/{PACKAGE}/launch/{LAUNCH.name}' in installed


def test_launch_arguments():
    tree = launch_tree()
    args = {}
    for c in calls(tree, 'DeclareLaunchArgument'):
        kw = {k.arg: k.value for k in c.keywords}
        default = kw.get('default_value')
        args[_eval(c.args[0], {})] = default
    assert set(args) >= {'scenario', 'mode', 'bag', 'params_file'}
    scenario = _eval(args['scenario'], {})
    installed = installed_files()
    assert f'share/{PACKAGE}/config/scenarios/{scenario}.yaml' in installed
    assert _eval(args['mode'], {}) in ('lockstep', 'realtime')
    used = {_eval(c.args[0], {}) for c in calls(tree, 'LaunchConfiguration')}
    assert used == set(args), f'declared {sorted(args)} but used {sorted(used)}'


def test_node_parameters_exist():
    """Every parameter the launch file sets is one the node declares."""
    from dataclasses import fields

    from hopper_sim.ros.node_params import NODE_GROUPS
    declared = {node: {f.name for f in fields(g)} for node, g in NODE_GROUPS.items()}
    declared['record'].add('topics')
    for node in calls(launch_tree(), 'Node'):
        kw = {k.arg: k.value for k in node.keywords}
        exe = _eval(kw['executable'], {})
        for item in kw['parameters'].elts:
            if isinstance(item, ast.Dict):
                names = {_eval(k, {}) for k in item.keys}
                unknown = names - declared[exe] - {'use_sim_time'}
                assert not unknown, f'{exe}: unknown parameters {unknown}'


def test_security_environment_defaults(monkeypatch):
    """ros2 launch gives the nodes the same private defaults as `hopper launch`, and the
    user's own environment wins (EnvironmentVariable with a default)."""
    from hopper_sim.app import launcher
    env = {}
    for c in calls(launch_tree(), 'SetEnvironmentVariable'):
        name = _eval(c.args[0], {})
        value = c.args[1]
        assert isinstance(value, ast.Call) and value.func.id == 'EnvironmentVariable'
        assert _eval(value.args[0], {}) == name        # the user's value first
        env[name] = _eval(next(k.value for k in value.keywords if k.arg == 'default_value'), {})
    assert env == {'ROS_DOMAIN_ID': str(launcher.DEFAULT_DOMAIN_ID),
                   'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    monkeypatch.delenv('ROS_DOMAIN_ID', raising=False)
    monkeypatch.delenv('ROS_AUTOMATIC_DISCOVERY_RANGE', raising=False)
    got = launcher.ros_env(None)
    assert {k: got[k] for k in env} == env
    monkeypatch.setenv('ROS_DOMAIN_ID', '7')
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET')
    got = launcher.ros_env(None)
    assert (got['ROS_DOMAIN_ID'], got['ROS_AUTOMATIC_DISCOVERY_RANGE']) == ('7', 'SUBNET')
