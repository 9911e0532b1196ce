"""Structured mutation fuzzing of the loop messages' CDR decoders (tests/cdr_mutations.py):
thousands of valid messages with one length, string, size or byte mutated, a fixed seed. No
case raises anything but a CdrError naming its check, and every check of the decoders is
reached (the count of refusals by reason shows it)."""
import pytest
from cdr_mutations import MESSAGES, outcomes

CASES = 3000


@pytest.mark.parametrize('name', sorted(MESSAGES))
def test_every_mutated_message_is_decoded_or_refused_by_a_named_check(name):
    seen = outcomes(name, CASES)
    assert sum(seen.values()) == CASES
    # the length checks are reached: a length past the end, a message cut off inside a field
    # or a length, a frame_id without its NUL; and many mutations still decode (lengths of
    # 0 or 1 less, bytes inside numbers)
    for check in ('past the end', 'cut off', 'length cut off', 'string', 'too short',
                  'accepted'):
        assert seen[check] > 20, (check, dict(seen))
