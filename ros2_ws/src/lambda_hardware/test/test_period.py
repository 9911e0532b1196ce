"""RobotPeriod: the robot's side of a period (numbering, robot time, the delay line, the plant's
stop), on a driver that records what it was asked to do."""
import numpy as np
import pytest

from lambda_hardware.driver import PlantFault, RobotSample
from lambda_hardware.period import RobotPeriod
from lambda_hardware.supervisor import CommandSupervisor

PERIOD = 0.001


class RecordingDriver:
    """Steps a sled position by the force held (x += f dt), faults past ``fault_at`` m."""

    def __init__(self, fault_at: float = np.inf):
        self.fault_at = fault_at
        self.steps = []                    # (force, duration) of every step asked for
        self.reset_to(0.0)

    def reset_to(self, x: float) -> None:
        self._sample = RobotSample(0.0, np.array([x]), np.zeros(1), np.zeros(2), np.zeros(2),
                                   (0.0, 0.0))

    def sample(self) -> RobotSample:
        return self._sample

    def step(self, force, period):
        self.steps.append((tuple(force), period))
        s = self._sample
        self._sample = RobotSample(s.time + period, s.q + force[0] * period, s.qd, s.tip,
                                   s.tip_velocity, tuple(force))
        if self._sample.q[0] > self.fault_at:
            raise PlantFault(f'limit switch at {self._sample.q[0]:.3f} m')
        return self._sample

    def reset(self, sled_position=None):
        if sled_position is not None and sled_position[0] < 0:
            raise ValueError('off the rail')
        self.reset_to(0.0 if sled_position is None else sled_position[0])
        return self._sample


def robot(delay: int = 1, fault_at: float = np.inf) -> RobotPeriod:
    supervisor = CommandSupervisor(60.0, 0.005, 0.02, delay_samples=delay, max_age=5)
    supervisor.enable(0.0)
    return RobotPeriod(RecordingDriver(fault_at), supervisor, PERIOD)


def run(rp: RobotPeriod, commands: dict, periods: int, step_periods: int = 1) -> list:
    """``periods`` periods, the command ``commands[k]`` answering sample k; the forces applied."""
    applied = []
    for _ in range(periods):
        force = rp.force()
        k = rp.counter
        if k in commands:
            assert rp.supervisor.offer(k, commands[k], k, rp.time) == ''
        applied.append(rp.integrate(force, step_periods))
        rp.next_sample(step_periods)
    return applied


@pytest.mark.parametrize('delay', [1, 2])
def test_the_command_answering_k_acts_d_periods_later(delay):
    rp = robot(delay)
    applied = run(rp, {k: (float(k + 1), 0.0) for k in range(6)}, 6)
    # the force over [t_k, t_(k+1)] is the command answering k - d (zero before the first)
    assert [f[0] for f in applied] == [0.0] * delay + [float(k + 1) for k in range(6 - delay)]
    assert rp.driver.steps[-1] == (applied[-1], PERIOD)
    assert rp.counter == 6 and rp.time == pytest.approx(6 * PERIOD)


def test_overrun_periods_advance_robot_time_not_the_sample_number():
    rp = robot()
    run(rp, {}, 3, step_periods=2)          # each period coasted through one instant
    assert rp.counter == 3 and rp.ticks == 6 and rp.time == pytest.approx(6 * PERIOD)
    assert [d for _, d in rp.driver.steps] == [2 * PERIOD] * 3


def test_a_plant_fault_stops_the_plant_until_a_reset():
    rp = robot(delay=1, fault_at=0.05)          # 20 N moves the sled 20 mm per period
    applied = run(rp, {k: (20.0, 0.0) for k in range(10)}, 10)
    assert 'limit switch' in rp.fault and rp.robot_fault == rp.fault
    # the third period with force leaves the travel: it applied none, nor any after it
    assert applied == [(0.0, 0.0)] + [(20.0, 0.0)] * 2 + [(0.0, 0.0)] * 7
    assert len(rp.driver.steps) == 4                              # no integration after it
    assert rp.sample().applied_force == (0.0, 0.0)
    assert rp.counter == 10                                       # samples still numbered
    with pytest.raises(ValueError, match='off the rail'):
        rp.reset([-1.0])
    assert rp.fault and rp.counter == 10                          # a refused reset: no change
    rp.reset([0.002])
    assert (rp.fault, rp.counter, rp.ticks) == ('', 0, 0)
    assert rp.sample().q[0] == 0.002 and rp.supervisor.last_counter == -1
    assert run(rp, {0: (5.0, 0.0)}, 3) == [(0.0, 0.0), (5.0, 0.0), (5.0, 0.0)]   # runs again


def test_a_drive_trip_is_the_robots_fault_but_does_not_stop_the_plant():
    rp = robot()
    rp.supervisor.offer(0, (1e308, 0.0), 0, 0.0)
    assert rp.robot_fault.startswith('drives tripped') and rp.fault == ''
    run(rp, {}, 30)
    assert len(rp.driver.steps) == 30 and rp.force() == (0.0, 0.0)
    rp.reset()
    assert rp.robot_fault.startswith('drives tripped')      # only an acknowledge clears it

