"""Generate the ``mwcv_msgs`` (and ``tf2_msgs``) ROS 2 interfaces and install them into this virtualenv.

Each package of :data:`PACKAGES` (``interfaces/<pkg>``) is built, stamped and installed on its
own, in order, by the steps below; ``tf2_msgs`` carries upstream's ``TFMessage`` (same names and
fields, hence the same type hash) because /tf needs it and no tf2_msgs wheel exists.

Run as::

    .venv/bin/python -m mwcv_msgs_py.build_interfaces            # build if out of date
    .venv/bin/python -m mwcv_msgs_py.build_interfaces --force    # always rebuild
    .venv/bin/python -m mwcv_msgs_py.build_interfaces --check    # exit 1 if out of date
    .venv/bin/python -m mwcv_msgs_py.build_interfaces --uninstall

Why this is hand-written
------------------------
ROS 2 custom messages (``.msg`` files) have to be turned into C/C++/Python code and
compiled into typesupport libraries by the rosidl CMake machinery
(``rosidl_generate_interfaces``).  Normally ``colcon build`` drives that and a
``setup.bash`` puts the install space on ``AMENT_PREFIX_PATH`` / ``LD_LIBRARY_PATH`` /
``PYTHONPATH``.  This project installs ROS 2 Jazzy from PyPI wheels only: colcon and the
``ros2`` CLI are not available there, and users should not have to source anything.  So this
module does, by hand, the small part of colcon that one ament_cmake package needs:

1. Checks the tools: cmake and ninja (the PyPI wheels in ``.venv/bin``), a C and a C++
   compiler, the Python headers, numpy, and the rosidl generator wheels of the ``msgs``
   extra (``pip install -e '.[msgs]'``).
2. Hashes the inputs (``interfaces/mwcv_msgs/{package.xml,CMakeLists.txt,msg/*.msg}``, this
   recipe, the Python version and the versions of the installed ROS/numpy wheels) and
   compares that with the stamp written by the last successful install
   (``<venv>/share/mwcv_msgs/mwcv_build_stamp.json``).  If it matches and every installed
   file is still there, it prints "up to date" and exits: a fast no-op.
3. Otherwise configures the package with CMake (Ninja generator, ``BUILD_TESTING=OFF``,
   ``CMAKE_PREFIX_PATH``/``AMENT_PREFIX_PATH`` = the venv, ``CMAKE_INSTALL_PREFIX`` = the venv,
   ``Python3_EXECUTABLE`` = this interpreter) in a fresh build directory
   ``<repo>/build/mwcv_msgs``, builds it and installs it.
   The ROS wheels' exported CMake targets (``<dep>::<dep>__rosidl_generator_py``) hard-code the
   wheel build host's Python and numpy include directories (``/opt/python/cp311-cp311/...``),
   which do not exist here and make CMake's generate step fail.  Instead of patching the
   installed wheel files, a small CMake snippet is injected with ``CMAKE_PROJECT_INCLUDE``;
   at the end of the configure step it rewrites those include directories of the imported
   targets to this interpreter's Python and numpy include directories (in memory only).
4. Before installing, removes the files listed in the previous stamp (so a renamed or
   deleted message does not leave stale files behind), then ``ninja install``s into the venv
   exactly like the ROS wheels lay out their packages:

   * ``<venv>/lib/libmwcv_msgs__rosidl_*.so`` -- on the library path that the
     ``ros_wheels_bootstrapper`` ``.pth`` sets for every venv Python (it re-execs with
     ``LD_LIBRARY_PATH`` += ``sys.prefix/lib``), which is also where rosidl's typesupport
     dispatch (``rcpputils::find_library_path``) looks for the typesupport libraries;
   * ``<venv>/lib/python3.11/site-packages/mwcv_msgs/`` (+ ``mwcv_msgs-*.egg-info``) -- the
     Python message classes and their C extension modules;
   * ``<venv>/share/mwcv_msgs/`` (``.msg``/``.idl``/type-description ``.json``, CMake config,
     package.xml) and ``<venv>/share/ament_index/resource_index/*/mwcv_msgs`` -- the same
     ament index the ROS wheels use, found by ament_index_python when
     ``AMENT_PREFIX_PATH`` contains the venv (as for the wheels' own packages);
   * ``<venv>/include/mwcv_msgs/`` -- C/C++ headers, for completeness.

5. Verifies in a fresh interpreter that every message type imports, loads its typesupport and
   serializes, then writes the stamp (hash + list of installed files).

Logs of each step are kept in the build directory; on failure the tail of the failing
step's log is printed together with the command that failed.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.metadata
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import time
from pathlib import Path

PACKAGE_NAME = 'mwcv_msgs'
#: Every interface package built here, in build order. ``tf2_msgs`` (issue 16) is the upstream
#: package's ``TFMessage`` only (same package, message and field names, so its RIHS01 type hash
#: is the one rosbags, RViz and tf2 compute): no tf2_msgs wheel exists on PyPI and /tf needs it.
PACKAGES = ('mwcv_msgs', 'tf2_msgs')
# Bump when the build recipe changes in a way that must trigger a rebuild.
RECIPE_VERSION = 1

HERE = Path(__file__).resolve().parent
PKG_SRC = HERE / 'interfaces' / PACKAGE_NAME
STAMP_NAME = 'mwcv_build_stamp.json'


def pkg_src(pkg: str = PACKAGE_NAME) -> Path:
    """Source directory of an interface package (``interfaces/<pkg>``)."""
    return HERE / 'interfaces' / pkg

# Distributions whose version changes the generated code / ABI (hashed into the stamp).
_HASHED_DIST_PREFIXES = ('ros-rosidl', 'ros-std-msgs', 'ros-builtin-interfaces', 'ros-rmw',
                         'ros-geometry-msgs',
                         'ros-fastcdr', 'ros-fastrtps', 'ros-rcutils', 'ros-ament-cmake')
_HASHED_DISTS = ('numpy',)

# Injected with -DCMAKE_PROJECT_INCLUDE: rewrites the wheel build host's Python / numpy
# include directories in the imported targets' INTERFACE_INCLUDE_DIRECTORIES (in memory)
# just before CMake's generate step checks that they exist.
_FIX_WHEEL_INCLUDES_CMAKE = r'''
# Generated by mwcv_msgs_py.build_interfaces -- do not edit.
function(_mwcv_fix_wheel_include_dirs)
  get_property(_targets DIRECTORY "${CMAKE_SOURCE_DIR}" PROPERTY IMPORTED_TARGETS)
  set(_count 0)
  foreach(_target IN LISTS _targets)
    get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT _dirs)
      continue()
    endif()
    set(_new_dirs)
    set(_changed FALSE)
    foreach(_dir IN LISTS _dirs)
      if(_dir MATCHES "^${MWCV_WHEEL_BUILD_PREFIX_REGEX}/include/python[0-9.]+$")
        set(_dir "${MWCV_PYTHON_INCLUDE_DIR}")
        set(_changed TRUE)
      elseif(_dir MATCHES "^${MWCV_WHEEL_BUILD_PREFIX_REGEX}/.*/numpy/(_core/)?include$")
        set(_dir "${MWCV_NUMPY_INCLUDE_DIR}")
        set(_changed TRUE)
      endif()
      list(APPEND _new_dirs "${_dir}")
    endforeach()
    if(_changed)
      list(REMOVE_DUPLICATES _new_dirs)
      set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_new_dirs}")
      math(EXPR _count "${_count} + 1")
    endif()
  endforeach()
  message(STATUS "mwcv: pointed ${_count} imported wheel targets at this Python/numpy")
endfunction()
cmake_language(DEFER DIRECTORY "${CMAKE_SOURCE_DIR}" CALL _mwcv_fix_wheel_include_dirs)
'''
# The manylinux build host of the ROS wheels (e.g. /opt/python/cp311-cp311).
_WHEEL_BUILD_PREFIX_REGEX = '/opt/python/[^/]+'

_VERIFY_SNIPPET = r'''
import importlib, sys
from rclpy.serialization import serialize_message, deserialize_message
pkg, names = sys.argv[1], sys.argv[2:]
mod = importlib.import_module(f"{pkg}.msg")
for name in names:
    cls = getattr(mod, name)
    cls.__class__.__import_type_support__()
    if cls.__class__._TYPE_SUPPORT is None:
        raise SystemExit(f"{pkg}/msg/{name}: typesupport did not load")
    msg = cls()
    if deserialize_message(serialize_message(msg), cls) != msg:
        raise SystemExit(f"{pkg}/msg/{name}: serialization round trip failed")
print("ok", len(names))
'''


class BuildError(RuntimeError):
    """A step failed; the message says which and why."""


def _log(msg: str, pkg: str = PACKAGE_NAME) -> None:
    print(f'[{pkg}] {msg}', flush=True)


# --------------------------------------------------------------------------- inputs / stamp
def _msg_files(pkg: str = PACKAGE_NAME) -> list[Path]:
    return sorted((pkg_src(pkg) / 'msg').glob('*.msg'))


def _dist_versions() -> dict[str, str]:
    versions = {}
    for dist in importlib.metadata.distributions():
        name = (dist.metadata['Name'] or '').lower().replace('_', '-')
        if name.startswith(_HASHED_DIST_PREFIXES) or name in _HASHED_DISTS:
            versions[name] = dist.version
    return dict(sorted(versions.items()))


def compute_input_hash(prefix: Path, pkg: str = PACKAGE_NAME) -> str:
    """Hash of everything that determines the installed artefacts."""
    h = hashlib.sha256()

    def add(label: str, data: bytes) -> None:
        h.update(label.encode() + b'\0' + hashlib.sha256(data).digest())

    add('recipe', f'{RECIPE_VERSION}\n{_FIX_WHEEL_INCLUDES_CMAKE}'.encode())
    add('python', f'{sys.version}\n{sys.executable}\n{prefix}'.encode())
    add('dists', json.dumps(_dist_versions()).encode())
    for name in ('package.xml', 'CMakeLists.txt'):
        add(name, (pkg_src(pkg) / name).read_bytes())
    for path in _msg_files(pkg):
        add(f'msg/{path.name}', path.read_bytes())
    return h.hexdigest()


def stamp_path(prefix: Path, pkg: str = PACKAGE_NAME) -> Path:
    return prefix / 'share' / pkg / STAMP_NAME


def read_stamp(prefix: Path, pkg: str = PACKAGE_NAME) -> dict | None:
    try:
        return json.loads(stamp_path(prefix, pkg).read_text())
    except (OSError, ValueError):
        return None


def is_up_to_date(prefix: Path, input_hash: str, pkg: str = PACKAGE_NAME) -> tuple[bool, str]:
    stamp = read_stamp(prefix, pkg)
    if stamp is None:
        return False, 'not installed (no stamp)'
    if stamp.get('input_hash') != input_hash:
        return False, 'inputs changed since the last build'
    missing = [f for f in stamp.get('installed_files', []) if not (prefix / f).exists()]
    if missing:
        return False, f'{len(missing)} installed file(s) missing, e.g. {missing[0]}'
    if not stamp.get('installed_files'):
        return False, 'stamp lists no installed files'
    return True, 'up to date'


def uninstall(prefix: Path, pkg: str = PACKAGE_NAME) -> int:
    """Remove the files recorded in the stamp (and the stamp). Returns the count removed."""
    stamp = read_stamp(prefix, pkg)
    files = list(stamp.get('installed_files', [])) if stamp else []
    removed = 0
    dirs: set[Path] = set()
    for rel in files:
        relpath = Path(rel)
        if relpath.is_absolute() or '..' in relpath.parts:
            continue  # only ever touch files inside the prefix
        path = prefix / relpath
        if path.is_file() or path.is_symlink():
            path.unlink()
            removed += 1
        dirs.update(prefix / p for p in relpath.parents if p != Path('.'))
    sp = stamp_path(prefix, pkg)
    if sp.exists():
        sp.unlink()
    dirs.add(sp.parent)
    # Byte-code caches of the removed Python modules, and empty directories that CMake
    # installed without listing them in its manifest (e.g. include/.../dds_fastrtps).
    for d in list(dirs):
        if pkg not in d.relative_to(prefix).parts or not d.is_dir():
            continue
        for root, subdirs, _files in os.walk(d, topdown=False):
            for sub in subdirs:
                sub_path = Path(root) / sub
                if sub == '__pycache__':
                    shutil.rmtree(sub_path, ignore_errors=True)
                else:
                    try:
                        sub_path.rmdir()
                    except OSError:
                        pass
    # Remove directories left empty, deepest first (shared ones like lib/ stay).
    for d in sorted(dirs, key=lambda p: len(p.parts), reverse=True):
        try:
            d.rmdir()
        except OSError:
            pass
    return removed


# --------------------------------------------------------------------------- tools
def _find_tool(name: str, prefix: Path) -> str | None:
    candidate = Path(sys.executable).parent / name
    if candidate.is_file() and os.access(candidate, os.X_OK):
        return str(candidate)
    candidate = prefix / 'bin' / name
    if candidate.is_file() and os.access(candidate, os.X_OK):
        return str(candidate)
    return shutil.which(name)


def check_tools(prefix: Path, pkg: str = PACKAGE_NAME) -> dict[str, str]:
    problems = []
    tools = {}
    hint_msgs = "install the 'msgs' extra: .venv/bin/pip install -e '.[msgs]'"

    for tool in ('cmake', 'ninja'):
        path = _find_tool(tool, prefix)
        if path:
            tools[tool] = path
        else:
            problems.append(f'{tool} not found ({hint_msgs})')

    for var, names in (('CC', ('cc', 'gcc', 'clang')), ('CXX', ('c++', 'g++', 'clang++'))):
        path = os.environ.get(var) or next(filter(None, map(shutil.which, names)), None)
        if path:
            tools[var] = path
        else:
            problems.append(f'no {"C" if var == "CC" else "C++"} compiler found '
                            f'(tried {", ".join(names)}; e.g. apt-get install build-essential)')

    py_include = sysconfig.get_paths()['include']
    if not (Path(py_include) / 'Python.h').is_file():
        problems.append(f'Python headers missing: {py_include}/Python.h '
                        '(install the python3-dev package of this interpreter)')
    tools['python_include'] = py_include

    try:
        import numpy
        tools['numpy_include'] = numpy.get_include()
    except ImportError:
        problems.append('numpy is not installed in this interpreter')

    for module in ('ament_package', 'catkin_pkg', 'rosidl_generator_py', 'rosidl_pycommon',
                   'rosidl_parser', 'em', 'lark'):
        if importlib.util.find_spec(module) is None:
            problems.append(f'Python module {module!r} missing ({hint_msgs})')

    for pkg in ('ament_cmake', 'ament_cmake_ros', 'rosidl_default_generators',
                'rosidl_core_generators', 'python_cmake_module', 'std_msgs',
                'builtin_interfaces', 'rosidl_typesupport_fastrtps_c',
                *(('geometry_msgs',) if pkg == 'tf2_msgs' else ())):
        if not (prefix / 'share' / pkg / 'cmake').is_dir():
            problems.append(f'CMake package {pkg!r} missing under {prefix}/share ({hint_msgs})')

    if problems:
        raise BuildError('missing build prerequisites:\n  - ' + '\n  - '.join(problems))
    return tools


# --------------------------------------------------------------------------- build
def _run(step: str, cmd: list[str], log: Path, env: dict[str, str], cwd: Path) -> float:
    t0 = time.monotonic()
    with log.open('w') as fh:
        fh.write('$ ' + ' '.join(cmd) + '\n')
        fh.flush()
        proc = subprocess.run(cmd, cwd=cwd, env=env, stdout=fh, stderr=subprocess.STDOUT,
                              stdin=subprocess.DEVNULL, check=False)
    dt = time.monotonic() - t0
    if proc.returncode != 0:
        lines = log.read_text(errors='replace').splitlines()
        tail = '\n'.join('    ' + line for line in lines[-40:])
        raise BuildError(f'{step} failed (exit {proc.returncode}) after {dt:.1f} s\n'
                         f'  command: {" ".join(cmd)}\n  full log: {log}\n'
                         f'  last lines:\n{tail}')
    return dt


def _default_build_dir(pkg: str = PACKAGE_NAME) -> Path:
    repo = HERE.parent.parent  # <repo>/src/mwcv_msgs_py -> <repo>
    if (repo / 'pyproject.toml').is_file():
        return repo / 'build' / pkg
    # Not running from a source checkout (non-editable install): use a temp dir.
    import tempfile
    return Path(tempfile.gettempdir()) / f'{pkg}-build-{os.getuid()}'


def build_and_install(prefix: Path, build_dir: Path, jobs: int | None,
                      pkg: str = PACKAGE_NAME) -> list[str]:
    tools = check_tools(prefix, pkg)
    _log(f'building {len(_msg_files(pkg))} messages from {pkg_src(pkg)}', pkg)
    _log(f'build dir {build_dir}, install prefix {prefix}', pkg)

    # A fresh build dir every time: no stale generated files from removed messages, no
    # CMake cache from another prefix/interpreter.
    if build_dir.exists():
        shutil.rmtree(build_dir)
    build_dir.mkdir(parents=True)
    fix_file = build_dir / 'mwcv_fix_wheel_includes.cmake'
    fix_file.write_text(_FIX_WHEEL_INCLUDES_CMAKE)

    env = dict(os.environ)
    bin_dir = str(Path(sys.executable).parent)
    env['PATH'] = os.pathsep.join([bin_dir, str(prefix / 'bin'), env.get('PATH', '/usr/bin:/bin')])
    ament = [str(prefix)] + [p for p in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
                             if p and p != str(prefix)]
    env['AMENT_PREFIX_PATH'] = os.pathsep.join(ament)
    env['CC'] = tools['CC']
    env['CXX'] = tools['CXX']
    env.pop('CMAKE_PREFIX_PATH', None)

    purelib = Path(sysconfig.get_paths()['purelib'])
    try:
        python_install_dir = purelib.relative_to(prefix)
    except ValueError:
        python_install_dir = Path('lib') / f'python{sys.version_info[0]}.{sys.version_info[1]}' \
            / 'site-packages'

    configure = [
        tools['cmake'], '-G', 'Ninja', '-S', str(pkg_src(pkg)), '-B', str(build_dir),
        f'-DCMAKE_MAKE_PROGRAM={tools["ninja"]}',
        '-DCMAKE_BUILD_TYPE=Release',
        '-DBUILD_TESTING=OFF',
        f'-DCMAKE_PREFIX_PATH={prefix}',
        f'-DCMAKE_INSTALL_PREFIX={prefix}',
        '-DCMAKE_INSTALL_LIBDIR=lib',
        f'-DPython3_EXECUTABLE={sys.executable}',
        '-DPython3_FIND_STRATEGY=LOCATION',
        '-DPython3_FIND_VIRTUALENV=FIRST',
        f'-DPYTHON_INSTALL_DIR={python_install_dir.as_posix()}',
        f'-DCMAKE_PROJECT_INCLUDE={fix_file}',
        f'-DMWCV_WHEEL_BUILD_PREFIX_REGEX={_WHEEL_BUILD_PREFIX_REGEX}',
        f'-DMWCV_PYTHON_INCLUDE_DIR={tools["python_include"]}',
        f'-DMWCV_NUMPY_INCLUDE_DIR={tools["numpy_include"]}',
    ]
    dt = _run('cmake configure', configure, build_dir / 'configure.log', env, build_dir)
    _log(f'configured in {dt:.1f} s', pkg)

    build = [tools['cmake'], '--build', str(build_dir)]
    if jobs:
        build += ['--parallel', str(jobs)]
    dt = _run('build', build, build_dir / 'build.log', env, build_dir)
    _log(f'compiled in {dt:.1f} s', pkg)

    # Remove what the previous build installed, then install the new build.
    removed = uninstall(prefix, pkg)
    if removed:
        _log(f'removed {removed} files of the previous install', pkg)
    dt = _run('install', [tools['cmake'], '--install', str(build_dir)],
              build_dir / 'install.log', env, build_dir)

    manifest = build_dir / 'install_manifest.txt'
    installed = []
    for line in manifest.read_text().splitlines():
        path = Path(line.strip())
        if not line.strip():
            continue
        try:
            rel = path.relative_to(prefix).as_posix()
        except ValueError:
            raise BuildError(f'install wrote outside the prefix {prefix}: {path}') from None
        if rel not in installed:
            installed.append(rel)
    _log(f'installed {len(installed)} files in {dt:.1f} s', pkg)
    return installed


def verify(prefix: Path, pkg: str = PACKAGE_NAME) -> None:
    names = [p.stem for p in _msg_files(pkg)]
    env = {k: v for k, v in os.environ.items()
           if k not in ('_ROS_WHEELS_BOOTSTRAP_COMPLETE', 'PYTHONPATH')}
    proc = subprocess.run([sys.executable, '-c', _VERIFY_SNIPPET, pkg, *names], env=env,
                          capture_output=True, text=True, check=False, timeout=120,
                          stdin=subprocess.DEVNULL, cwd=str(prefix))
    if proc.returncode != 0:
        raise BuildError('installed interfaces failed to load in a fresh interpreter:\n'
                         + (proc.stdout + proc.stderr)[-3000:])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog='python -m mwcv_msgs_py.build_interfaces',
        description='Generate and install the mwcv_msgs ROS 2 interfaces into this venv.')
    parser.add_argument('--force', action='store_true', help='rebuild even if up to date')
    parser.add_argument('--check', action='store_true',
                        help='only report whether the install is up to date (exit 1 if not)')
    parser.add_argument('--uninstall', action='store_true',
                        help='remove the installed interfaces and exit')
    parser.add_argument('--prefix', type=Path, default=None,
                        help='install prefix (default: this virtualenv, sys.prefix)')
    parser.add_argument('--build-dir', type=Path, default=None,
                        help='build directory (default: <repo>/build/mwcv_msgs)')
    parser.add_argument('-j', '--jobs', type=int, default=None, help='parallel build jobs')
    args = parser.parse_args(argv)

    if args.prefix is None:
        if sys.prefix == sys.base_prefix:
            print('[mwcv_msgs] error: not running inside a virtualenv; refusing to install into '
                  f'the system interpreter prefix {sys.prefix}. Use the project venv '
                  '(.venv/bin/python -m mwcv_msgs_py.build_interfaces) or pass --prefix.',
                  file=sys.stderr)
            return 2
        prefix = Path(sys.prefix)
    else:
        prefix = args.prefix
    prefix = prefix.resolve()

    if args.uninstall:
        for pkg in PACKAGES:
            n = uninstall(prefix, pkg)
            _log(f'uninstalled ({n} files removed from {prefix})', pkg)
        return 0
    if args.build_dir is not None and len(PACKAGES) > 1:
        build_root = args.build_dir  # one sub-directory per package
    else:
        build_root = None
    stale = False
    for pkg in PACKAGES:
        rc = _build_package(prefix, pkg, args, None if build_root is None else build_root / pkg)
        if rc == 1 and args.check:
            stale = True
        elif rc:
            return rc
    return 1 if stale else 0


def _build_package(prefix: Path, pkg: str, args, build_dir: Path | None) -> int:
    """Check / build / install one interface package; 0 ok, 1 stale (--check) or failed."""
    t0 = time.monotonic()
    try:
        if not _msg_files(pkg):
            raise BuildError(f'no .msg files found in {pkg_src(pkg) / "msg"}')
        input_hash = compute_input_hash(prefix, pkg)
        ok, reason = is_up_to_date(prefix, input_hash, pkg)
        if args.check:
            _log(reason, pkg)
            return 0 if ok else 1
        if ok and not args.force:
            _log(f'up to date in {prefix} (use --force to rebuild)', pkg)
            return 0
        _log('rebuilding: ' + ('--force' if ok else reason), pkg)
        build_dir = (build_dir or _default_build_dir(pkg)).resolve()
        installed = build_and_install(prefix, build_dir, args.jobs, pkg)
        verify(prefix, pkg)
        stamp = {
            'package': pkg,
            'input_hash': input_hash,
            'recipe_version': RECIPE_VERSION,
            'python': sys.executable,
            'built_at': time.strftime('%Y-%m-%dT%H:%M:%S%z'),
            'messages': [p.stem for p in _msg_files(pkg)],
            'installed_files': installed,
        }
        sp = stamp_path(prefix, pkg)
        sp.parent.mkdir(parents=True, exist_ok=True)
        tmp = sp.with_suffix('.tmp')
        tmp.write_text(json.dumps(stamp, indent=1) + '\n')
        tmp.replace(sp)
    except BuildError as exc:
        print(f'[{pkg}] error: {exc}', file=sys.stderr, flush=True)
        return 1
    _log(f'done in {time.monotonic() - t0:.1f} s: {pkg} installed into {prefix}', pkg)
    return 0


if __name__ == '__main__':
    sys.exit(main())
