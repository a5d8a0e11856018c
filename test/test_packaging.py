"""Packaging checks: the colcon (ament_python) install layout and package.xml.

The install below repeats what colcon-core's Python build task runs for an
ament_python package without --symlink-install:

    setup.py egg_info --egg-base B build --build-base B/build \
        install --prefix P --record B/install.log \
        --single-version-externally-managed

so the layout checked here is the one `ros2 run` / launch_ros will see.
"""

import ast
import json
import os
import re
import subprocess
import sys
import sysconfig
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = 'hopper_sim'
EXECUTABLES = ('hopper', 'sim', 'controller', 'teleop', 'record', 'viz')
PYTHON_PACKAGES = ('hopper_sim', 'hopper_control')

# exec_depend names that resolve on Jazzy: ROS packages and rosdep keys.
KNOWN_EXEC_DEPENDS = {
    'rclpy', 'ament_index_python', 'builtin_interfaces', 'rcl_interfaces',
    'std_msgs', 'sensor_msgs', 'nav_msgs', 'geometry_msgs', 'rosgraph_msgs',
    'visualization_msgs', 'diagnostic_msgs', 'std_srvs',
    'launch', 'launch_ros', 'ros2launch', 'rosbag2_storage_mcap',
    'robot_state_publisher', 'rviz2', 'tf2_ros', 'tf2_ros_py', 'tf2_msgs',
    'python3-numpy', 'python3-yaml', 'python3-matplotlib',
    'python3-numba', 'python3-rosbags-pip', 'python3-backports-zstd-pip',
    'python3-mcap-pip', 'python3-foxglove-sdk-pip', 'python3-tqdm',
    'python3-distributed',
}
REQUIRED_EXEC_DEPENDS = {
    'rclpy', 'ament_index_python', 'std_msgs', 'sensor_msgs', 'nav_msgs',
    'geometry_msgs', 'rosgraph_msgs', 'visualization_msgs', 'diagnostic_msgs',
    'std_srvs', 'python3-numpy', 'python3-yaml',
    'python3-matplotlib', 'python3-numba', 'python3-rosbags-pip', 'python3-tqdm',
    'rcl_interfaces', 'launch', 'launch_ros', 'ros2launch',
}
# install_requires (pip name) -> rosdep key that provides it under ROS.
PIP_TO_ROSDEP = {
    'numpy': 'python3-numpy',
    'numba': 'python3-numba',
    'rosbags': 'python3-rosbags-pip',
    'pyyaml': 'python3-yaml',
    'matplotlib': 'python3-matplotlib',
    'backports.zstd': 'python3-backports-zstd-pip',
    'mcap': 'python3-mcap-pip',
    'tqdm': 'python3-tqdm',
    'distributed': 'python3-distributed',
}

# the viz work's test-only libraries (setup.py 'test' extra) -> rosdep key; foxglove-sdk
# (the 'viz' extra, hopper viz) has no rosdep key: pip only
TEST_PIP_TO_ROSDEP = {
    'yourdfpy': 'python3-yourdfpy-pip',
    'urdf-parser-py': 'python3-urdfdom-py',
    'websockets': 'python3-websockets',
}
OPTIONAL_PIP = {'viz': {'foxglove-sdk'}}


def _source_files(pattern):
    return sorted(p.name for p in ROOT.glob(pattern))


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory):
    """Install the package into a fresh prefix the way `colcon build` does."""
    base = tmp_path_factory.mktemp('colcon')
    build = base / 'build' / PACKAGE
    prefix = base / 'install'
    build.mkdir(parents=True)
    before = {p.name for p in ROOT.iterdir()}
    cmd = [
        sys.executable, 'setup.py',
        'egg_info', '--egg-base', os.path.relpath(build, ROOT),
        'build', '--build-base', str(build / 'build'),
        'install', '--prefix', str(prefix),
        '--record', str(build / 'install.log'),
        '--single-version-externally-managed',
    ]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, f'{cmd}\n{proc.stdout}\n{proc.stderr}'
    record = (build / 'install.log').read_text().split()
    init = next(Path(r) for r in record if r.endswith('hopper_sim/__init__.py'))
    site = init.parent.parent
    return {
        'prefix': prefix,
        'site': site,
        'record': record,
        'new_in_source': {p.name for p in ROOT.iterdir()} - before,
        'egg_info': next(site.glob('hopper_sim-*.egg-info')),
    }


def _env(inst):
    env = dict(os.environ)
    env['AMENT_PREFIX_PATH'] = str(inst['prefix'])
    env['PYTHONPATH'] = str(inst['site'])
    return env


def _run_python(inst, code, tmp_path):
    proc = subprocess.run(
        [sys.executable, '-c', code], cwd=tmp_path, env=_env(inst),
        capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_install_leaves_source_tree_clean(colcon_install):
    assert not colcon_install['new_in_source']


def test_ament_index_finds_package(colcon_install, tmp_path):
    out = _run_python(colcon_install, (
        'import json\n'
        'from ament_index_python.packages import '
        'get_package_prefix, get_package_share_directory\n'
        f'print(json.dumps([get_package_prefix({PACKAGE!r}), '
        f'get_package_share_directory({PACKAGE!r})]))\n'), tmp_path)
    prefix = colcon_install['prefix'].resolve()
    assert Path(out[0]).resolve() == prefix
    assert Path(out[1]).resolve() == prefix / 'share' / PACKAGE


def test_share_holds_manifest_and_marker(colcon_install):
    prefix = colcon_install['prefix']
    marker = prefix / 'share/ament_index/resource_index/packages' / PACKAGE
    assert marker.is_file()
    installed = prefix / 'share' / PACKAGE / 'package.xml'
    assert installed.read_bytes() == (ROOT / 'package.xml').read_bytes()


@pytest.mark.parametrize('subdir', ['config', 'config/scenarios'])
def test_config_installed(colcon_install, subdir):
    share = colcon_install['prefix'] / 'share' / PACKAGE / subdir
    installed = sorted(p.name for p in share.glob('*.yaml'))
    assert installed == _source_files(f'{subdir}/*.yaml')


def test_main_config_installed(colcon_install):
    assert (ROOT / 'config' / 'hopper.yaml').is_file()
    share = colcon_install['prefix'] / 'share' / PACKAGE / 'config'
    assert (share / 'hopper.yaml').is_file()
    # the suite's Fast DDS profile (app/launcher.py: ros_env), found in the share
    assert (share / 'fastdds.xml').read_bytes() == (ROOT / 'config' / 'fastdds.xml').read_bytes()


@pytest.mark.parametrize('subdir, patterns', [('urdf', ('*.urdf',)),
                                              ('viz', ('*.json', '*.rviz'))])
def test_viz_files_installed(colcon_install, subdir, patterns):
    share = colcon_install['prefix'] / 'share' / PACKAGE / subdir
    for pattern in patterns:
        source = _source_files(f'{subdir}/{pattern}')
        assert source, f'no {subdir}/{pattern} in the source tree'
        assert sorted(p.name for p in share.glob(pattern)) == source


def test_extras_declare_the_viz_libraries(colcon_install):
    requires = (colcon_install['egg_info'] / 'requires.txt').read_text()
    sections = dict(re.findall(r'\[(\w+)\]\n([^\[]*)', requires))
    test = {re.match(r'[A-Za-z0-9_.\-]+', r).group(0).lower() for r in sections['test'].split()}
    assert set(TEST_PIP_TO_ROSDEP) <= test, set(TEST_PIP_TO_ROSDEP) - test
    for extra, names in OPTIONAL_PIP.items():
        assert set(sections[extra].split()) == names


def test_version_stated_once(manifest, colcon_install):
    import hopper_sim
    assert _texts(manifest, 'version') == [hopper_sim.__version__]


def test_launch_installed(colcon_install):
    share = colcon_install['prefix'] / 'share' / PACKAGE / 'launch'
    assert sorted(p.name for p in share.glob('*.py')) == _source_files('launch/*.py')
    assert (ROOT / 'launch' / 'hopper.launch.py').is_file()
    assert (share / 'hopper.launch.py').is_file()


def test_executables_in_lib_package_dir(colcon_install):
    prefix = colcon_install['prefix']
    libexec = prefix / 'lib' / PACKAGE
    for name in EXECUTABLES:
        exe = libexec / name
        assert exe.is_file(), f'{exe} missing'
        assert os.access(exe, os.X_OK), f'{exe} not executable'
        assert not (prefix / 'bin' / name).exists(), f'{name} leaked into bin/'


def test_installed_code_is_the_one_imported(colcon_install, tmp_path):
    out = _run_python(colcon_install, (
        'import json, importlib\n'
        f'print(json.dumps([importlib.import_module(m).__file__ for m in {PYTHON_PACKAGES!r}]))\n'
    ), tmp_path)
    site = colcon_install['site'].resolve()
    for path in out:
        assert Path(path).resolve().is_relative_to(site), path


def test_installed_hopper_cli_runs(colcon_install, tmp_path):
    exe = colcon_install['prefix'] / 'lib' / PACKAGE / 'hopper'
    proc = subprocess.run([str(exe), '--help'], cwd=tmp_path, env=_env(colcon_install),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert 'usage' in proc.stdout.lower()


def test_pip_install_puts_hopper_on_path():
    """The other half of the design (setup.cfg): pip writes scripts to bin/."""
    from importlib import metadata
    # Look in site-packages only: `python -m pytest` puts the source tree on
    # sys.path, and its hopper_sim.egg-info (left by `pip install -e`) has no
    # INSTALLER record.
    site_dirs = sorted({sysconfig.get_path('purelib'), sysconfig.get_path('platlib')})
    dists = [d for d in metadata.distributions(path=site_dirs)
             if (d.metadata['Name'] or '').replace('-', '_').lower() == PACKAGE]
    if not dists:
        pytest.skip('hopper_sim is not installed in this interpreter')
    if (dists[0].read_text('INSTALLER') or '').strip() != 'pip':
        pytest.skip('hopper_sim was not installed by pip here')
    scripts = Path(sysconfig.get_path('scripts'))
    for name in EXECUTABLES:
        assert (scripts / name).is_file(), f'{name} not in {scripts}'


# -- package.xml ----------------------------------------------------------

@pytest.fixture(scope='module')
def manifest():
    return ET.parse(ROOT / 'package.xml').getroot()


def _texts(root, tag):
    return [e.text.strip() for e in root.findall(tag)]


def test_manifest_basics(manifest):
    assert manifest.tag == 'package'
    assert manifest.get('format') == '3'
    assert _texts(manifest, 'name') == [PACKAGE]
    assert _texts(manifest, 'license') == ['Apache-2.0']
    maintainers = manifest.findall('maintainer')
    assert maintainers and all(m.get('email') for m in maintainers)
    assert manifest.findtext('description', '').strip()
    assert _texts(manifest, 'export/build_type') == ['ament_python']
    assert 'python3-pytest' in _texts(manifest, 'test_depend')


def test_manifest_exec_depends(manifest):
    deps = _texts(manifest, 'exec_depend')
    assert len(deps) == len(set(deps)), 'duplicate exec_depend'
    assert set(deps) <= KNOWN_EXEC_DEPENDS, set(deps) - KNOWN_EXEC_DEPENDS
    assert set(deps) >= REQUIRED_EXEC_DEPENDS, REQUIRED_EXEC_DEPENDS - set(deps)


def test_manifest_matches_setup_py(manifest, colcon_install):
    egg = colcon_install['egg_info']
    pkg_info = (egg / 'PKG-INFO').read_text()
    version = next(line.split(':', 1)[1].strip() for line in pkg_info.splitlines()
                   if line.startswith('Version:'))
    assert _texts(manifest, 'version') == [version]
    # Base requirements are the lines before the first [extra] section.
    requires = (egg / 'requires.txt').read_text().split('[', 1)[0].split()
    deps = set(_texts(manifest, 'exec_depend'))
    for req in requires:
        name = re.match(r'[A-Za-z0-9_.\-]+', req).group(0).lower()
        assert name in PIP_TO_ROSDEP, f'install_requires {name!r} has no rosdep mapping'
        assert PIP_TO_ROSDEP[name] in deps, f'{PIP_TO_ROSDEP[name]} missing from package.xml'


# -- package.xml against the imports ------------------------------------------

#: top-level import name -> the package.xml key that provides it (None: the standard
#: library: ``compression.zstd`` from Python 3.14, imported with a fallback)
IMPORT_TO_KEY = {
    'numpy': 'python3-numpy', 'numba': 'python3-numba', 'yaml': 'python3-yaml',
    'llvmlite': 'python3-numba',    # numba's code generator, installed with it
    'matplotlib': 'python3-matplotlib', 'rosbags': 'python3-rosbags-pip',
    'mcap': 'python3-mcap-pip', 'backports': 'python3-backports-zstd-pip',
    'compression': None,
    'rclpy': 'rclpy', 'ament_index_python': 'ament_index_python',
    'rcl_interfaces': 'rcl_interfaces', 'builtin_interfaces': 'builtin_interfaces',
    'std_msgs': 'std_msgs', 'sensor_msgs': 'sensor_msgs', 'nav_msgs': 'nav_msgs',
    'geometry_msgs': 'geometry_msgs', 'rosgraph_msgs': 'rosgraph_msgs',
    'visualization_msgs': 'visualization_msgs', 'diagnostic_msgs': 'diagnostic_msgs',
    'std_srvs': 'std_srvs', 'launch': 'launch', 'launch_ros': 'launch_ros',
    'tf2_msgs': 'tf2_msgs', 'foxglove': 'python3-foxglove-sdk-pip',
    'tqdm': 'python3-tqdm', 'distributed': 'python3-distributed',
    # test-only
    'pytest': 'python3-pytest', 'hypothesis': 'python3-hypothesis', 'sympy': 'python3-sympy',
    'urdf_parser_py': 'urdfdom_py', 'yourdfpy': 'python3-yourdfpy-pip',
    'websockets': 'python3-websockets',
}
#: imports of the lint test alone, from the venv's dev tools (the 'test' extra: ruff and
#: import-linter have no rosdep keys; tools/run_tests.sh runs them, not colcon test)
DEV_ONLY = {'grimp'}
RUNTIME_DIRS = ('hopper_sim', 'hopper_control', 'launch')
TEST_DIRS = ('test', 'tools')
#: a message package named as ``pkg/msg/Type`` in a string: imported by name
#: (hopper_sim.ros.codec.msg_class, from conventions.TOPIC_TYPES and the codecs)
_MSG_TYPE = re.compile(r'^([a-z][a-z0-9_]*)/(msg|srv)/[A-Z]\w*$')


def _local_modules():
    return {p.stem for d in (*RUNTIME_DIRS, *TEST_DIRS, 'bench') for p in (ROOT / d).glob('*.py')}


def _imports(dirs):
    """Third-party top-level names each source file imports (ast), and the message
    packages its string literals name; -> {name: [files]}."""
    local = _local_modules() | set(PYTHON_PACKAGES) | {'__future__'}
    out = {}
    for d in dirs:
        for path in sorted((ROOT / d).rglob('*.py')):
            tree = ast.parse(path.read_text(), str(path))
            for node in ast.walk(tree):
                names = []
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                elif isinstance(node, ast.Constant) and isinstance(node.value, str):
                    m = _MSG_TYPE.match(node.value)
                    names = [m.group(1)] if m else []
                for name in names:
                    top = name.split('.')[0]
                    if top in sys.stdlib_module_names or top in local:
                        continue
                    out.setdefault(top, []).append(str(path.relative_to(ROOT)))
    return out


def _keys(imports):
    unmapped = sorted(set(imports) - set(IMPORT_TO_KEY) - DEV_ONLY)
    assert not unmapped, f'imports without a package.xml key in IMPORT_TO_KEY: ' \
        f'{ {n: imports[n][:2] for n in unmapped} }'
    return {IMPORT_TO_KEY[n] for n in imports if n in IMPORT_TO_KEY} - {None}


def test_every_import_is_declared_and_every_declared_dependency_is_used(manifest):
    """ast over the package (and the launch file, and the tests): each third-party import
    has its package.xml key; each exec_depend is imported by the package (the launch
    file's runner ros2launch aside), each test_depend by the tests only."""
    exec_deps = set(_texts(manifest, 'exec_depend'))
    test_deps = set(_texts(manifest, 'test_depend'))
    runtime = _keys(_imports(RUNTIME_DIRS))
    assert list((ROOT / 'launch').glob('*.launch.py'))
    runtime.add('ros2launch')          # `ros2 launch hopper_sim hopper.launch.py`
    tests = _keys(_imports(TEST_DIRS))
    assert runtime <= exec_deps, f'imported, not exec_depend: {sorted(runtime - exec_deps)}'
    assert exec_deps <= runtime, f'exec_depend never imported: {sorted(exec_deps - runtime)}'
    assert tests - runtime <= test_deps, \
        f'imported by the tests, not test_depend: {sorted(tests - runtime - test_deps)}'
    assert test_deps <= tests - runtime, \
        f'test_depend unused or already exec_depend: {sorted(test_deps - (tests - runtime))}'
    # the map is about real imports: every key it names is one of the two lists
    assert set(IMPORT_TO_KEY.values()) - {None} <= exec_deps | test_deps


def test_setup_py_test_extra_holds_the_test_depends(colcon_install):
    extra = (colcon_install['egg_info'] / 'requires.txt').read_text().split('[test]', 1)[1]
    names = {re.match(r'[A-Za-z0-9_.\-]+', r).group(0).lower() for r in extra.split()
             if not r.startswith('[')}
    for key in ('python3-hypothesis', 'python3-sympy', 'python3-pytest'):
        assert key.removeprefix('python3-') in names, (key, names)
