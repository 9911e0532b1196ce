"""The `ros2` verbs' session (lambda_common.cli.base.Session): Ctrl-C is raised between two
slices of spinning, never inside rclpy or a callback, and a teardown that hangs in the
middleware does not keep the verb from ending. Each case runs in a process of its own (the
session takes rclpy's global context and SIGINT)."""
import subprocess
import sys
import textwrap

import pytest

from lambda_common.cli.base import TEARDOWN_LIMIT


def run(script: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-c', textwrap.dedent(script)], capture_output=True,
                          text=True, timeout=timeout)


def test_ctrl_c_in_a_callback_is_raised_after_it_between_two_slices():
    out = run('''
        import os, signal
        from lambda_common.cli.base import Session
        steps = []
        def callback():
            if not steps:
                os.kill(os.getpid(), signal.SIGINT)     # Ctrl-C in the middle of a callback
                steps.append('callback ended')
        with Session('sigint') as session:
            session.node.create_timer(0.01, callback)
            try:
                session.spin_until(lambda: False, 10.0)
                steps.append('no interrupt')
            except KeyboardInterrupt:
                steps.append('interrupted')
            # the interrupt was taken: the session spins on (as send_goal's cancel does)
            steps.append('spun on' if not session.spin_until(lambda: False, 0.2) else '?')
        print(steps)
    ''')
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "['callback ended', 'interrupted', 'spun on']", out.stdout


def test_a_second_ctrl_c_before_the_first_was_raised_raises_at_once():
    out = run('''
        import os, signal, time
        from lambda_common.cli.base import Session
        with Session('sigint_twice') as session:
            os.kill(os.getpid(), signal.SIGINT)          # marked: nothing spins yet
            try:
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(1.0)
                print('not raised')
            except KeyboardInterrupt:
                print('raised at once')
    ''')
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == 'raised at once', out.stdout


@pytest.mark.slow                 # it waits out the teardown's limit
def test_a_verb_whose_middleware_teardown_hangs_ends_with_its_exit_code():
    out = run('''
        import argparse, sys, threading
        from lambda_common import cli, process
        from lambda_common.cli.base import Session
        process.end_ros = lambda *_: threading.Event().wait()    # a teardown that never ends
        def verb(_args):
            with Session('hung_teardown'):
                print('verb done')
            return 3
        sys.exit(cli.main(argparse.Namespace(main=verb), run=None))
    ''', timeout=TEARDOWN_LIMIT + 30)
    assert out.returncode == 3, (out.stdout, out.stderr)
    assert out.stdout == 'verb done\n'
    assert f'did not shut down within {TEARDOWN_LIMIT:g} s' in out.stderr
