"""launch/hopper.launch.py, checked without `launch`: evaluated against stand-ins.

``launch`` and ``launch_ros`` exist only on a ROS 2 install, so the test gives
the launch file stand-in modules whose actions just keep their arguments, calls
generate_launch_description() and runs its OpaqueFunction with the launch
arguments of a context.  Every node must be a console script setup.py declares,
the launch file must be installed by setup.py's data_files, the launch arguments
must be the table's (hopper_sim.app.system), and the Node actions must match the
processes ``hopper launch`` starts, field by field, in each mode.
"""
import ast
import importlib.util
import os
import sys
import types
from glob import glob
from pathlib import Path

import pytest
import yaml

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


class _Action:
    """A stand-in for any launch action, substitution or event: keeps its arguments."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class _LaunchConfiguration(_Action):
    performed: set = set()

    def perform(self, context):
        _LaunchConfiguration.performed.add(self.args[0])
        return context.launch_configurations[self.args[0]]


class _LaunchDescription(_Action):
    @property
    def entities(self):
        return list(self.args[0])


STANDINS = {
    'launch': {'LaunchDescription': _LaunchDescription},
    'launch.actions': {n: type(n, (_Action,), {}) for n in (
        'DeclareLaunchArgument', 'EmitEvent', 'OpaqueFunction', 'RegisterEventHandler',
        'SetEnvironmentVariable', 'GroupAction', 'IncludeLaunchDescription')},
    'launch.conditions': {n: type(n, (_Action,), {}) for n in ('IfCondition', 'UnlessCondition')},
    'launch.event_handlers': {'OnProcessExit': type('OnProcessExit', (_Action,), {})},
    'launch.events': {'Shutdown': type('Shutdown', (_Action,), {})},
    'launch.substitutions': {'LaunchConfiguration': _LaunchConfiguration,
                             **{n: type(n, (_Action,), {}) for n in (
                                 'EnvironmentVariable', 'PythonExpression', 'TextSubstitution')}},
    'launch_ros': {},
    'launch_ros.actions': {'Node': type('Node', (_Action,), {})},
    'launch_ros.parameter_descriptions': {'ParameterValue': type('ParameterValue', (_Action,), {})},
}


@pytest.fixture
def description(monkeypatch):
    """generate_launch_description() of the launch file, with the stand-ins."""
    for name, attrs in STANDINS.items():
        mod = types.ModuleType(name)
        mod.__dict__.update(attrs)
        monkeypatch.setitem(sys.modules, name, mod)
    spec = importlib.util.spec_from_file_location('hopper_launch_file', LAUNCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.generate_launch_description()


def of_kind(entities, kind):
    return [e for e in entities if type(e).__name__ == kind]


def declared(desc):
    """launch argument -> default value."""
    return {a.args[0]: a.kwargs['default_value'] for a in of_kind(desc.entities,
                                                                    'DeclareLaunchArgument')}


def suite(desc, **values):
    """The actions of the launch file's OpaqueFunction for these launch arguments."""
    context = types.SimpleNamespace(launch_configurations={**declared(desc), **values})
    [opaque] = of_kind(desc.entities, 'OpaqueFunction')
    return opaque.kwargs['function'](context)


def nodes_of(actions):
    """node name -> {executable, params_file, params, nice} of each Node action."""
    out = {}
    for node in of_kind(actions, 'Node'):
        kw = node.kwargs
        assert kw['package'] == PACKAGE
        files = [p for p in kw['parameters'] if isinstance(p, str)]
        assert len(files) <= 1 and all(isinstance(p, (str, dict)) for p in kw['parameters'])
        params = {}
        for p in kw['parameters']:
            if isinstance(p, dict):
                params.update(p)
        prefix = (kw.get('prefix') or '').split()
        assert prefix in ([], ['nice', '-n', prefix[-1] if prefix else ''])
        out[kw['name']] = {'executable': kw['executable'], 'params_file': files[0] if files
                           else None, 'params': params, 'nice': int(prefix[-1]) if prefix else 0,
                           'namespace': '/' + (kw['namespace'] or ''),   # relative
                           'remappings': [tuple(r) for r in kw['remappings']]}
    return out


def processes_of(cmds, nice):
    """The same fields of ``hopper launch``'s command lines (values read as rcl reads them)."""
    out = {}
    for name, cmd in cmds.items():
        assert cmd[1:3] == ['-m', 'hopper_sim.app.cli'] and cmd[4] == '--ros-args'
        rest, params, params_file, namespace, remaps = cmd[5:], {}, None, '/', []
        while rest:
            flag, value, *rest = rest
            if flag == '--params-file':
                params_file = value
            elif flag == '-r':
                key, _, to = value.partition(':=')
                if key == '__ns':
                    namespace = to
                else:
                    remaps.append((key, to))
            else:
                assert flag == '-p', cmd
                key, _, text = value.partition(':=')
                params[key] = yaml.safe_load(text)
        out[name] = {'executable': cmd[3], 'params_file': params_file, 'params': params,
                     'nice': nice[name], 'namespace': namespace, 'remappings': remaps}
    return out


def test_executables_are_console_scripts(description):
    scripts = console_scripts()
    nodes = nodes_of(suite(description, bag='/tmp/hopper_bag'))
    assert set(nodes) == {'sim', 'controller', 'teleop', 'record'}
    for name, node in nodes.items():
        exe = node['executable']
        assert exe == name
        assert exe in scripts, f'{exe}: not a console script of setup.py ({sorted(scripts)})'
        module, _, func = scripts[exe].partition(':')
        path = ROOT / (module.replace('.', '/') + '.py')
        assert path.exists(), f'{exe} -> {scripts[exe]}: {path} missing'
        assert f'def {func}(' in path.read_text(), f'{path} has no {func}()'


def test_referenced_files_are_installed(description):
    installed = installed_files()
    # the launch file itself is installed, and so is the params file each node gets
    assert f'share/{PACKAGE}/launch/{LAUNCH.name}' in installed
    for node in nodes_of(suite(description, bag='/tmp/hopper_bag')).values():
        if node['params_file'] is not None:
            rel = Path(node['params_file']).relative_to(ROOT)
            assert f'share/{PACKAGE}/{rel}' in installed, f'{rel}: not installed by data_files'


def test_launch_arguments(description):
    from hopper_sim.app import system
    args = declared(description)
    assert set(args) >= {'scenario', 'mode', 'bag', 'storage', 'params_file', 'duration'}
    assert args == {k: default for k, (default, _) in system.LAUNCH_ARGUMENTS.items()}
    assert all(a.kwargs['description'] for a in of_kind(description.entities,
                                                          'DeclareLaunchArgument'))
    installed = installed_files()
    assert f'share/{PACKAGE}/config/scenarios/{args["scenario"]}.yaml' in installed
    assert args['mode'] in ('', *system.MODES)
    _LaunchConfiguration.performed.clear()
    suite(description)
    assert _LaunchConfiguration.performed == set(args), 'every declared argument is used'
    with pytest.raises(ValueError, match='mode'):
        suite(description, mode='fast')
    with pytest.raises(ValueError, match='publish_markers'):
        suite(description, publish_markers='yes')


def test_node_parameters_exist(description):
    """Every parameter the launch file sets is one the node declares."""
    from dataclasses import fields

    from hopper_sim.ros.node_params import NODE_GROUPS
    declared_params = {node: {f.name for f in fields(g)} for node, g in NODE_GROUPS.items()}
    declared_params['record'].add('topics')
    for mode in ('lockstep', 'realtime'):
        for name, node in nodes_of(suite(description, mode=mode, bag='/tmp/b')).items():
            unknown = set(node['params']) - declared_params[name] - {'use_sim_time'}
            assert not unknown, f'{name}: unknown parameters {unknown}'


def test_the_run_ends_with_teleop(description):
    actions = suite(description)
    [handler] = of_kind(actions, 'RegisterEventHandler')
    on_exit = handler.args[0]
    assert on_exit.kwargs['target_action'].kwargs['name'] == 'teleop'
    [emit] = on_exit.kwargs['on_exit']
    assert type(emit.kwargs['event']).__name__ == 'Shutdown'


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
@pytest.mark.parametrize('namespace', ['', 'hopper1'])
def test_launch_file_and_hopper_launch_start_the_same_nodes(description, mode, namespace,
                                                            tmp_path):
    """ros2 launch and ``hopper launch`` with the same arguments: the same nodes, with
    the same executable, params file, parameters (as rcl reads the command line),
    niceness, namespace and remaps.  The launch file is given no params_file: the
    scenario's own is used, as ``hopper launch`` does."""
    from hopper_sim.app import launcher
    sc_file, pf, sc = launcher.resolved_scenario('fig2', {'control.K1': 0.5}, 2.0, tmp_path)
    bag, stats = str(tmp_path / 'bag'), str(tmp_path / 'stats.json')
    args = launcher.launch_args(sc_file, pf, sc, bag, mode, 'sqlite3', stats, rt_priority=7,
                                namespace=namespace)
    cmds = launcher.node_commands(args, python='python3')
    processes = processes_of(cmds, {n: s.nice for n, s in zip(
        cmds, __import__('hopper_sim.app.system', fromlist=['nodes']).nodes(args))})
    nodes = nodes_of(suite(description, scenario=str(sc_file), mode=mode, bag=bag,
                           storage='sqlite3', duration='2.0', rt_priority='7',
                           stats_file=stats, namespace=namespace))
    assert list(cmds) == ['record', 'controller', 'sim', 'teleop']
    assert nodes == processes
    # every node in the namespace, its clock remapped to the namespace's own
    assert {n['namespace'] for n in nodes.values()} == {'/' + namespace}
    assert all(n['remappings'] == [('/clock', 'clock')] for n in nodes.values())
    # what those are: the facts both must agree on
    lockstep = mode == 'lockstep'
    assert nodes['sim']['params']['mode'] == mode
    assert nodes['sim']['params']['duration'] == 2.0
    assert nodes['sim']['params']['start_paused'] is True
    assert nodes['controller']['params']['lockstep'] is lockstep
    assert nodes['teleop']['params']['sync'] is lockstep
    # lockstep: the sim keeps pace with the recorder; its writing thread yields the cores
    # only beside a chain at the default scheduling (here the chain is at SCHED_RR)
    assert nodes['record']['params'] == {'bag': bag, 'storage': 'sqlite3',
                                         'scenario': str(sc_file),
                                         'rt_priority': 7 if lockstep else 0, 'nice': 0,
                                         'use_sim_time': False}
    # with a bag the first state waits for the recorder's word; lockstep then keeps pace
    assert nodes['sim']['params']['recorder'] == 'record'
    # lockstep: the first state also waits for the controller's word (its readers matched)
    assert nodes['sim']['params']['controller'] == ('controller' if lockstep else '')
    # the chain at its priority; in lockstep the recorder and teleop too, which it would
    # otherwise keep from a core
    assert {k: n['params']['rt_priority'] for k, n in nodes.items()} == \
        {'sim': 7, 'controller': 7, 'record': 7 if lockstep else 0,
         'teleop': 7 if lockstep else 0}
    assert {n['params']['wait_for_subscribers'] for k, n in nodes.items() if k != 'record'} == {2}
    # counted among the suite's own nodes: an observer does not stand in for the recorder
    assert {n['params']['subscriber_nodes'] for k, n in nodes.items() if k != 'record'} == \
        {'record,controller,sim,teleop'}
    assert nodes['sim']['params_file'] == nodes['controller']['params_file'] == str(pf)
    assert nodes['teleop']['params_file'] is None and nodes['record']['params_file'] is None
    assert (nodes['teleop']['nice'], nodes['sim']['nice'], nodes['controller']['nice']) == \
        (10, 0, 0)


def test_without_a_bag_no_recorder_and_one_subscriber_each(description):
    nodes = nodes_of(suite(description, bag=''))
    assert set(nodes) == {'sim', 'controller', 'teleop'}
    assert {n['params']['wait_for_subscribers'] for n in nodes.values()} == {1}
    assert {n['params']['subscriber_nodes'] for n in nodes.values()} == {'controller,sim,teleop'}


def test_command_line_values_read_back():
    """``hopper launch``'s -p values are read by rcl (YAML) as the values meant."""
    from hopper_sim.app.launcher import ros_arg
    for value in (True, False, 0, 7, 2.0, 1e-5, 1e22, -3.5, 0.1, '', 'fig10', '/tmp/a b/c.yaml',
                  'true', '1.5', '~', 'null'):
        text = ros_arg(value)
        assert yaml.safe_load(text) == value and type(yaml.safe_load(text)) is type(value), text
    with pytest.raises(ValueError, match='finite'):
        ros_arg(float('nan'))


def test_launch_file_leaves_the_environment_alone(description, monkeypatch):
    """ros2 launch runs the nodes in the user's environment: no action of the launch
    file sets ROS_DOMAIN_ID or the discovery range (or any variable), no Node gets an
    environment of its own, and building the suite changes nothing in os.environ.
    ``hopper launch`` keeps its isolated default (42, localhost), the user's values first."""
    import os

    from hopper_sim.app import launcher
    monkeypatch.delenv('ROS_DOMAIN_ID', raising=False)
    monkeypatch.delenv('ROS_AUTOMATIC_DISCOVERY_RANGE', raising=False)
    before = dict(os.environ)
    kinds = {type(e).__name__ for e in description.entities}
    assert kinds == {'DeclareLaunchArgument', 'OpaqueFunction'}, kinds
    for kw in ({}, {'scenario': ''}, {'namespace': 'a', 'bag': '/tmp/b'}):
        actions = suite(description, **kw)
        assert {type(a).__name__ for a in actions} <= {'Node', 'RegisterEventHandler'}
        for node in of_kind(actions, 'Node'):
            assert not {'env', 'additional_env'} & set(node.kwargs), node.kwargs
    assert dict(os.environ) == before
    text = LAUNCH.read_text()
    assert 'SetEnvironmentVariable' not in text and 'ROS_DOMAIN_ID=' not in text
    got = launcher.ros_env(None)
    assert (got['ROS_DOMAIN_ID'], got['ROS_AUTOMATIC_DISCOVERY_RANGE']) == \
        (str(launcher.DEFAULT_DOMAIN_ID), 'LOCALHOST')
    assert launcher.join_hint(got) == (f'export ROS_DOMAIN_ID={launcher.DEFAULT_DOMAIN_ID} '
                                       'ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST')
    monkeypatch.setenv('ROS_DOMAIN_ID', '7')
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET')
    got = launcher.ros_env(None)
    assert (got['ROS_DOMAIN_ID'], got['ROS_AUTOMATIC_DISCOVERY_RANGE']) == ('7', 'SUBNET')
    assert launcher.ros_env(9)['ROS_DOMAIN_ID'] == '9'


def test_hopper_launch_gives_its_nodes_the_suites_dds_profile_unless_the_user_chose_one(
        monkeypatch, tmp_path):
    """``hopper launch`` (launcher.ros_env) points Fast DDS at config/fastdds.xml, whose
    default writer heartbeats every 100 ms instead of Fast DDS's 3 s (a node's exit waits
    for its readers' acknowledgements, which come on a heartbeat), with no NACK
    suppression, and which leaves the
    transports as rmw_fastrtps makes them for the discovery range; a profile the user
    chose (either variable, or the working directory's default file) is left alone."""
    import xml.etree.ElementTree as ET

    from hopper_sim.app import launcher, system
    for var in system.DDS_PROFILE_CHOSEN:
        monkeypatch.delenv(var, raising=False)
    monkeypatch.chdir(tmp_path)
    got = launcher.ros_env(None)[system.DDS_PROFILE_VAR]
    assert Path(got) == Path(system.dds_profile_file()) == (ROOT / 'config' / 'fastdds.xml').resolve()
    ns = {'f': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    root = ET.parse(got).getroot()
    writer, = root.findall('.//f:data_writer', ns)
    assert writer.get('is_default_profile') == 'true'
    period = writer.find('f:times/f:heartbeatPeriod', ns)
    seconds = int(period.find('f:sec', ns).text) + int(period.find('f:nanosec', ns).text) / 1e9
    assert 0 < seconds <= 0.1, seconds       # Fast DDS's default: 3 s
    # no NACK suppression (Fast DDS's 0): at 10 ms lockstep ran 1.14x as fast, but a
    # reader frozen for seconds lost a stream twice as often (README, "hopper launch")
    assert writer.find('f:times/f:nackSupressionDuration', ns) is None
    # no participant profile: under LOCALHOST rmw_fastrtps appends its own transports to
    # a profile's, and two of each slowed discovery (README, "hopper launch")
    assert not root.findall('.//f:participant', ns)
    for var in system.DDS_PROFILE_CHOSEN:
        with monkeypatch.context() as m:
            m.setenv(var, str(tmp_path / 'mine.xml'))
            env = launcher.ros_env(None)
            assert env[var] == str(tmp_path / 'mine.xml')
            assert all(v == var or v not in env for v in system.DDS_PROFILE_CHOSEN), env
    (tmp_path / system.DDS_CWD_PROFILE).write_text('<profiles/>')
    assert not set(system.DDS_PROFILE_CHOSEN) & set(launcher.ros_env(None))


def test_without_a_scenario_the_sim_hops_unpaused_until_stopped(description):
    """scenario:='' is an open-ended run: realtime, the sim unpaused from the start, no
    script teleop, nothing that shuts the launch down; the params file is config/'s."""
    from hopper_sim.app import system
    actions = suite(description, scenario='')
    nodes = nodes_of(actions)
    assert set(nodes) == {'sim', 'controller'}
    assert not of_kind(actions, 'RegisterEventHandler')
    sim = nodes['sim']['params']
    assert (sim['start_paused'], sim['mode'], sim['duration'], sim['scenario']) == \
        (False, 'realtime', 0.0, '')
    assert nodes['controller']['params']['lockstep'] is False
    assert nodes['sim']['params_file'] == nodes['controller']['params_file'] == \
        system.default_params_file()
    assert Path(system.default_params_file()) == (ROOT / 'config' / 'hopper.yaml').resolve()
    # mode given: kept
    assert nodes_of(suite(description, scenario='', mode='lockstep'))['sim']['params'][
        'mode'] == 'lockstep'
    # the keyboard teleop of such a run: in its namespace, keyboard mode
    kb = system.keyboard_teleop(system.LaunchArgs(scenario='', namespace='/h/h1'))
    assert (kb.name, kb.namespace, kb.params['scenario']) == ('teleop', '/h/h1', '')


@pytest.mark.parametrize('bad', ['1abc', 'a//b', 'a b', 'ä', 'a-b'])
def test_a_bad_namespace_is_refused(description, bad):
    with pytest.raises(ValueError, match='namespace'):
        suite(description, namespace=bad)


def test_a_child_deaf_to_sigint_and_sigterm_is_killed_and_described(tmp_path):
    """What a hung node was doing is on the launcher's output before the SIGKILL."""
    import shutil
    import subprocess

    from hopper_sim.app import launcher
    spin = ("import signal\n"
            "for s in (signal.SIGINT, signal.SIGTERM): signal.signal(s, signal.SIG_IGN)\n"
            "print('ready', flush=True)\n"
            "while True: pass\n")
    proc = subprocess.Popen([sys.executable, "-c", spin], stdout=subprocess.PIPE, text=True,
                            preexec_fn=os.setsid)
    assert proc.stdout.readline() == "ready\n"
    children = {"sim": launcher.Child("sim", proc)}
    launcher.stop(children, ["sim"], sigint_wait=0.3, sigterm_wait=0.3, log_dir=str(tmp_path))
    ch = children["sim"]
    assert ch.code == -9
    assert "1 running" in ch.hung and " R " in ch.hung, ch.hung
    if shutil.which("gdb"):
        # the spinning thread's innermost native frames: the interpreter's loop
        assert (tmp_path / "sim.hung.txt").exists() and "stacks:" in ch.hung
        assert " in _PyEval" in ch.hung or "in PyEval" in ch.hung, ch.hung
