#!/usr/bin/env python3
"""Rewrite the ROS wheels' CMake export files to this venv's include directories.

The wheels were built under /opt/python/cp311-cp311, and their exported CMake targets name that
interpreter's Python and numpy include directories; CMake's generate step fails on non-existent
INTERFACE_INCLUDE_DIRECTORIES. Idempotent: a second run finds nothing to replace.
"""
import pathlib
import subprocess
import sys

BUILD_HOST_PYTHON_INCLUDE = '/opt/python/cp311-cp311/include/python3.11'
BUILD_HOST_NUMPY_INCLUDE = ('/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/'
                            'include')


def venv_include_dirs(venv: pathlib.Path) -> tuple[str, str]:
    code = ('import sysconfig, numpy; '
            'print(sysconfig.get_paths()["include"]); print(numpy.get_include())')
    out = subprocess.run([str(venv / 'bin' / 'python'), '-c', code], check=True,
                         capture_output=True, text=True).stdout.split()
    return out[0], out[1]


def main() -> int:
    venv = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else '.venv').resolve()
    python_include, numpy_include = venv_include_dirs(venv)
    changed = 0
    for path in (venv / 'share').glob('*/cmake/*Export.cmake'):
        text = path.read_text()
        new = (text.replace(BUILD_HOST_NUMPY_INCLUDE, numpy_include)
                   .replace(BUILD_HOST_PYTHON_INCLUDE, python_include))
        if new != text:
            path.write_text(new)
            changed += 1
    print(f'fix_cmake_exports: rewrote {changed} CMake export file(s) in {venv}/share')
    return 0


if __name__ == '__main__':
    sys.exit(main())
