"""Progress of long commands: a few plain lines off a terminal, one updating bar on one."""
import io

from lambda_common.progress import Progress


class Terminal(io.StringIO):
    def isatty(self):
        return True


def test_off_a_terminal_one_line_per_quarter():
    out = io.StringIO()
    bar = Progress(84, 'compare', stream=out)
    for i in range(1, 85):
        bar.update(i, last=f'run {i}')
    bar.close()
    lines = out.getvalue().splitlines()
    assert lines == ['compare: 25 % (last run 21)', 'compare: 50 % (last run 42)',
                     'compare: 75 % (last run 63)', 'compare: 100 % (last run 84)']


def test_progress_beyond_the_total_is_clamped_and_reported_once():
    out = io.StringIO()
    bar = Progress(10, 'goal', stream=out)
    bar.update(50)
    bar.update(11)
    assert out.getvalue().splitlines()[-1] == 'goal: 100 %'
    assert len(out.getvalue().splitlines()) == 4


def test_on_a_terminal_one_updating_bar():
    out = Terminal()
    bar = Progress(100, 'eight r-nlc', unit='%', stream=out)
    for p in range(0, 101, 5):
        bar.update(p, tip_error=f'{p / 100:.3f} mm')
    bar.close()
    text = out.getvalue()
    assert 'eight r-nlc: 100%' in text and 'tip error 1.000 mm' in text
    assert '\n' not in text.rstrip('\n')       # redrawn in place (carriage returns), one line
