"""`identify_friction`: on the exact plant it recovers the plant's friction (robot.yaml
sleds.friction) within 10 %, reports its fits and points, writes nothing but its JSON; bad
options are refused with a clear message."""
import json

import pytest

from lambda_bringup.identify_friction import main
from lambda_control.friction_identification import FITTED
from lambda_dynamics.parameters import default_parameters


@pytest.mark.slow
def test_on_the_exact_plant_it_recovers_the_plants_friction(tmp_path, capsys):
    """The default sweep (9 speeds both ways per sled, about 48 s of robot time, 15-20 s
    here): each sled's fit and the fit through both within 10 % of the plant's viscous,
    Coulomb, static and Stribeck values (measured: within 0.3, 0.2, 0.7 and 2.5 %), the
    residual RMS far below the friction (6 mN measured against 1.5 N)."""
    out = tmp_path / 'friction.json'
    assert main(['--json', str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(':')[0] for line in lines] == ['sled 1', 'sled 2', 'both sleds',
                                                      f'wrote {out}']
    assert sorted(p.name for p in tmp_path.iterdir()) == ['friction.json']
    report = json.loads(out.read_text())
    plant = default_parameters().friction
    for fit in (*report['sleds'], report['both']):
        for name in FITTED:
            assert fit['parameters'][name] == pytest.approx(plant[name], rel=0.10), name
        assert fit['rms_residual_n'] < 0.05 * plant['coulomb']
    assert len(report['both']['points']) == 2 * len(report['sweep']['speeds']) * 2
    assert {p['sled'] for p in report['sleds'][1]['points']} == {2}


@pytest.mark.parametrize('argv, message', [
    (['--speeds', '0.01,-0.02'], "argument --speeds: positive finite speeds"),
    (['--speeds', 'slow'], 'argument --speeds: comma-separated numbers'),
    (['--plant', 'rigid'], "argument --plant: invalid choice: 'rigid'"),
    (['--json', '/nonexistent/dir/friction.json'], '--json: no directory /nonexistent/dir'),
])
def test_bad_options_are_refused(argv, message, capsys):
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 2
    assert message in capsys.readouterr().err


def test_a_bad_file_or_sweep_is_refused_naming_it(tmp_path, capsys):
    missing = tmp_path / 'robot.yaml'
    assert main(['--params', str(missing)]) == 2
    assert str(missing) in capsys.readouterr().err
    assert main(['--speeds', '0.01,0.02,0.03']) == 2
    assert 'speeds: at least 4 different' in capsys.readouterr().err
    # 0.8 m/s for about 1.03 s (half the ramp, settling, the window) takes sled 1 from home
    # (0 m) to 0.83 m, past the rail's end (0.7 m): refused before the robot moves
    assert main(['--speeds', '0.5,0.6,0.7,0.8']) == 2
    error = capsys.readouterr().err
    assert '--speeds: the sweep from home (0.828 m each way at 0.8 m/s) would leave' in error
    assert 'sled 1 at 0.8279 m (sample 0) is outside the rail travel [-0.5, 0.7] m' in error
    assert list(tmp_path.iterdir()) == []
