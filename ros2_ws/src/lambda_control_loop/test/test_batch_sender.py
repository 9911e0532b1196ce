"""The loop's pipe to its publisher process: in lockstep the next batch goes out while the
publisher works on one, never more than two unanswered; in real time a send never waits; a
publisher that died raises instead of a wait for good."""
import multiprocessing
import threading

import pytest

from lambda_control_loop.publisher_process import BatchSender


def pipes():
    receiver, sender = multiprocessing.Pipe(duplex=False)
    acknowledged, acknowledge = multiprocessing.Pipe(duplex=False)
    return receiver, sender, acknowledged, acknowledge


def test_lockstep_keeps_at_most_two_batches_unanswered():
    receiver, sender, acknowledged, acknowledge = pipes()
    out = BatchSender(sender, acknowledged)
    out.send(b'1')                          # one on its way: no wait
    assert out.in_flight == 1
    answered, returned = threading.Event(), []

    def second():
        out.send(b'2')
        returned.append(answered.is_set())
    thread = threading.Thread(target=second)
    thread.start()
    # the second batch is written before the first is answered ...
    assert receiver.recv_bytes() == b'1' and receiver.recv_bytes() == b'2'
    answered.set()
    acknowledge.send_bytes(b'1')
    thread.join(10.0)
    # ... and its send returned only once the first was published
    assert returned == [True] and out.in_flight == 1
    acknowledge.send_bytes(b'1')            # the second published: taken without a wait
    out.send(b'3')
    assert receiver.recv_bytes() == b'3' and out.in_flight == 1


def test_real_time_sends_never_wait():
    receiver, sender = multiprocessing.Pipe(duplex=False)
    out = BatchSender(sender)
    for i in range(5):
        out.send(bytes([i]))
    assert [receiver.recv_bytes() for _ in range(5)] == [bytes([i]) for i in range(5)]
    assert out.in_flight == 0


def test_a_dead_publisher_raises_and_bad_settings_are_refused():
    receiver, sender, acknowledged, _ = pipes()
    out = BatchSender(sender, acknowledged, alive=lambda: False, in_flight=1)
    with pytest.raises(RuntimeError, match='publisher process ended'):
        out.send(b'1')                      # written, never answered
    assert receiver.recv_bytes() == b'1'
    with pytest.raises(ValueError, match='in_flight'):
        BatchSender(sender, acknowledged, in_flight=0)
