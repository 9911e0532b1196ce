"""The controller's own checks at its edge: references it refuses whatever sent them."""
import numpy as np

from lambda_control import assembly
from lambda_control.controller import ReferenceResult
from lambda_control.settings import load_controller_config
from lambda_dynamics.parameters import default_parameters


def test_a_reference_that_stretches_the_arms_is_refused(reduced):
    """Sleds 0.699 m apart: inside the rail, but 1 mm from the stretched arms' singular pose
    (the loop closes up to 0.7 m): refused with the reason, the goal's rest too."""
    ctl = assembly.build(default_parameters(), 'r-nlc', 'oracle', load_controller_config(),
                         reduced=reduced).controller
    n, N = reduced.n_independent, 3
    q = np.zeros((N, n))
    q[:, 1] = 0.35
    good = (np.arange(N) * 0.001, q.ravel(), np.zeros(N * n), np.zeros(N * n), np.zeros(2 * N),
            np.zeros(2 * N))
    assert ctl.offer_reference('a', 0.0, *good) == ReferenceResult.ACCEPTED
    q[2, 1] = 0.699
    result = ctl.offer_reference('b', 1.0, np.arange(N) * 0.001, q.ravel(), np.zeros(N * n),
                                 np.zeros(N * n), np.zeros(2 * N), np.zeros(2 * N))
    assert result == ReferenceResult.OUT_OF_TRAVEL
    assert 'sled distance 0.6990 m (sample 2) is outside the workspace' in ctl.reference_error
    assert ctl.offer_reference('b', 2.0, *good) == ReferenceResult.OUT_OF_TRAVEL
