"""The Foxglove layout of the stack (docs/foxglove/lambda_layout.json), built with the SDK's
layout types so that it stays valid: the deformed arms, the sleds, the planned path and the tip
trail in a 3D panel; tip error, sled forces, arm 1's elastic coordinate (true and estimated),
loop timing and the controller's mode. The same layout opens a live view and any recording.

`python -m lambda_bringup.foxglove_layout OUT.json` writes it (a test checks the committed file
is what this produces, and that every plotted field exists in its message).
"""
from __future__ import annotations

import pathlib
import sys

from lambda_common.topics import (
    COMMAND_TOPIC,
    CONTROLLER_STATUS_TOPIC,
    ESTIMATE_TOPIC,
    GROUND_TRUTH_TOPIC,
    LOOP_STATISTICS_TOPIC,
    MARKERS_TOPIC,
)

#: (panel title, [(message path, label)]) of the plots
PLOTS = (
    ('tip error, estimated (m)', [(f'{CONTROLLER_STATUS_TOPIC}.tip_error', 'controller')]),
    ('sled forces (N)', [(f'{GROUND_TRUTH_TOPIC}.applied_force[0]', 'F1 applied'),
                         (f'{GROUND_TRUTH_TOPIC}.applied_force[1]', 'F2 applied'),
                         (f'{COMMAND_TOPIC}.force[0]', 'F1 commanded'),
                         (f'{COMMAND_TOPIC}.force[1]', 'F2 commanded')]),
    ('arm 1 elastic coordinate (m)', [
        (f'{GROUND_TRUTH_TOPIC}.elastic_position[0]', 'true (plant, first shape)'),
        (f'{ESTIMATE_TOPIC}.q[2]', 'estimated')]),
    ('observer consistency (NIS per measurement)', [(f'{ESTIMATE_TOPIC}.nis_mean',
                                                      'windowed')]),
    ('loop per 1 s window', [(f'{LOOP_STATISTICS_TOPIC}.deadline_misses', 'deadline misses'),
                             (f'{LOOP_STATISTICS_TOPIC}.overruns', 'overruns')]),
)
MODE_PATH = f'{CONTROLLER_STATUS_TOPIC}.mode'


def build_layout():
    """The layout (foxglove.layouts.Layout)."""
    import foxglove.layouts as fl
    three_d = fl.ThreeDeePanel(title='robot (rail frame)', config=fl.ThreeDeeConfig(
        follow_tf='rail', topics={MARKERS_TOPIC: fl.BaseRendererRosMarkerTopicSettings(
            visible=True)}))
    plots = [fl.PlotPanel(title=title, config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=path, label=label, enabled=True) for path, label in series],
        show_legend=True)) for title, series in PLOTS]
    mode = fl.StateTransitionsPanel(title='controller mode (0 hold, 1 track, 2 stopped, '
                                          '3 calibrate)', config=fl.StateTransitionsConfig(
        paths=[fl.StateTransitionsSeries(value=MODE_PATH, label='mode')]))
    right = fl.SplitContainer(direction='column', items=[
        fl.SplitItem(proportion=1.0, content=panel) for panel in plots + [mode]])
    return fl.Layout(content=fl.SplitContainer(direction='row', items=[
        fl.SplitItem(proportion=1.2, content=three_d), fl.SplitItem(proportion=1.0,
                                                                     content=right)]))


def layout_json() -> str:
    import json
    return json.dumps(json.loads(build_layout().to_json()), indent=1, sort_keys=True) + '\n'


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print('usage: python -m lambda_bringup.foxglove_layout OUT.json', file=sys.stderr)
        return 2
    pathlib.Path(argv[0]).write_text(layout_json())
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
