"""ReferenceBuffer: all-or-nothing blocks, interpolation by time, lead, capacity."""
import math

import numpy as np
import pytest

from lambda_control.reference import ReferenceBuffer

N_I = 3


def block(t0, n, dt=0.001, slope=1.0):
    """n samples from t0 whose every column is slope * t (so interpolation is exact)."""
    t = t0 + dt * np.arange(n)
    col = slope * t[:, None]
    return t, np.repeat(col, N_I, 1), 2 * np.repeat(col, N_I, 1), 3 * np.repeat(col, N_I, 1), \
        np.repeat(col, 2, 1), -np.repeat(col, 2, 1)


def test_interpolates_linearly_and_applies_the_lead():
    buf = ReferenceBuffer(N_I)
    assert buf.extend(*block(1.0, 11))
    assert len(buf) == 11 and buf.covers(1.0) and buf.covers(1.01) and not buf.covers(1.011)
    ref, tip = buf.at(1.0045, lead=0.002)
    np.testing.assert_allclose(ref.q, [1.0045] * N_I, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ref.qd, [2 * 1.0045] * N_I, atol=1e-12)
    np.testing.assert_allclose(ref.qdd, [3 * 1.0065] * N_I, atol=1e-12)     # at t + lead
    np.testing.assert_allclose(ref.force_ff, [1.0065] * 2, atol=1e-12)
    np.testing.assert_allclose(tip, [-1.0045] * 2, atol=1e-12)
    # outside the samples: held at the ends
    np.testing.assert_allclose(buf.at(5.0)[0].q, [1.01] * N_I, atol=1e-12)
    np.testing.assert_allclose(buf.at(0.0)[0].q, [1.0] * N_I, atol=1e-12)


@pytest.mark.parametrize('spoil', ['nan', 'shape', 'not_increasing', 'empty'])
def test_malformed_blocks_are_refused_whole(spoil):
    buf = ReferenceBuffer(N_I)
    t, q, qd, qdd, f, tip = block(0.0, 5)
    if spoil == 'nan':
        q[2, 1] = math.nan
    elif spoil == 'shape':
        q = q[:, :2]
    elif spoil == 'not_increasing':
        t[3] = t[2]
    else:
        t, q, qd, qdd, f, tip = (a[:0] for a in (t, q, qd, qdd, f, tip))
    assert not buf.extend(t, q, qd, qdd, f, tip)
    assert len(buf) == 0


def test_a_block_must_continue_after_the_last_sample():
    buf = ReferenceBuffer(N_I)
    assert buf.extend(*block(0.0, 5))
    assert not buf.extend(*block(0.004, 5))        # overlaps the last sample
    assert buf.extend(*block(0.005, 5))
    assert buf.end_time == pytest.approx(0.009)


def test_capacity_keeps_the_newest_samples():
    buf = ReferenceBuffer(N_I, capacity=8)
    assert buf.extend(*block(0.0, 6)) and buf.extend(*block(0.006, 6))
    assert len(buf) == 8 and buf.times[0] == pytest.approx(0.004)
    buf.clear()
    assert len(buf) == 0 and not buf.covers(0.005) and buf.end_time == -math.inf
