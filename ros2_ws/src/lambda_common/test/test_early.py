"""lambda_common.early: an entry point takes the signals while its module imports."""
import signal
import sys

from lambda_common.early import guarded


def module(tmp_path, name, body):
    (tmp_path / f'{name}.py').write_text(body)
    sys.path.insert(0, str(tmp_path))
    return name


def test_a_signal_while_the_module_imports_ends_the_entry_point(tmp_path):
    name = module(tmp_path, 'signalled_on_import', 'import os, signal\n'
                  'os.kill(os.getpid(), signal.SIGINT)\n'
                  'def main():\n    raise AssertionError("the node must not start")\n')
    before = signal.getsignal(signal.SIGINT)
    try:
        assert guarded(name)() == 0
    finally:
        signal.signal(signal.SIGINT, before)
        sys.path.remove(str(tmp_path))


def test_without_a_signal_main_runs_with_the_handlers_given_back(tmp_path):
    name = module(tmp_path, 'quiet_on_import', 'import signal\n'
                  'def main():\n'
                  '    return 5 if signal.getsignal(signal.SIGINT) is signal.default_int_handler'
                  ' else 6\n')
    before = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        assert guarded(name)() == 5
    finally:
        signal.signal(signal.SIGINT, before)
        sys.path.remove(str(tmp_path))
