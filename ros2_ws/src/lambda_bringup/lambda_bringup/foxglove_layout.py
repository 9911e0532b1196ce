"""The Foxglove layout of the stack (docs/foxglove/lambda_layout.json), built with the SDK's
layout types so that it stays valid: the deformed arms, the sleds, the planned path, the tip
trail and the tf frames in a 3D panel, the diagnostics (summary and detail); the tip error (true,
from the live view, and estimated), sled forces, arm 1's elastic coordinate (true and
estimated), the deadline misses and the controller's mode; the nodes' parameters and buttons for
the in-process loop's lifecycle, the robot's reset and the acknowledge of a drive trip (the live
view's parameters and services capabilities). The same layout opens a live view and any
recording (the true tip error and the controls are the live view's).

`python -m lambda_bringup.foxglove_layout OUT.json` writes it (a test checks the committed file
is what this produces, and that every plotted field exists in its message).
"""
from __future__ import annotations

import json
import pathlib
import sys

from lambda_bringup.live_view import TRUE_TIP_ERROR_CHANNEL
from lambda_common.topics import (
    ACKNOWLEDGE_SERVICE,
    COMMAND_TOPIC,
    CONTROLLER_STATUS_TOPIC,
    DIAGNOSTICS_TOPIC,
    ESTIMATE_TOPIC,
    GROUND_TRUTH_TOPIC,
    LOOP_STATISTICS_TOPIC,
    MARKERS_TOPIC,
    RESET_SERVICE,
)

#: (panel title, [(message path, label)]) of the plots
PLOTS = (
    ('tip error (m)', [(f'{TRUE_TIP_ERROR_CHANNEL}.error_m', 'true (ground truth - reference)'),
                       (f'{CONTROLLER_STATUS_TOPIC}.tip_error', 'estimated (controller)')]),
    ('sled forces (N)', [(f'{GROUND_TRUTH_TOPIC}.applied_force[0]', 'F1 applied'),
                         (f'{GROUND_TRUTH_TOPIC}.applied_force[1]', 'F2 applied'),
                         (f'{COMMAND_TOPIC}.force[0]', 'F1 commanded'),
                         (f'{COMMAND_TOPIC}.force[1]', 'F2 commanded')]),
    ('arm 1 elastic coordinate (m)', [
        (f'{GROUND_TRUTH_TOPIC}.elastic_position[0]', 'true (plant, first shape)'),
        (f'{ESTIMATE_TOPIC}.q[2]', 'estimated')]),
    ('observer consistency (NIS per measurement)', [(f'{ESTIMATE_TOPIC}.nis_mean',
                                                      'windowed')]),
    ('deadline misses per 1 s window', [
        (f'{LOOP_STATISTICS_TOPIC}.deadline_misses', 'deadline misses'),
        (f'{LOOP_STATISTICS_TOPIC}.overruns', 'overruns')]),
)
MODE_PATH = f'{CONTROLLER_STATUS_TOPIC}.mode'
_ACTIVATE, _DEACTIVATE = 3, 4       # lifecycle_msgs/msg/Transition ids
#: (button, service, its type, request as JSON) of the control buttons (the default deployment's
#: node; another node's lifecycle: the free service call below them)
SERVICE_BUTTONS = (
    ('activate control_loop', '/control_loop/change_state', 'lifecycle_msgs/srv/ChangeState',
     {'transition': {'id': _ACTIVATE}}),
    ('deactivate control_loop (sleds stopped and held)', '/control_loop/change_state',
     'lifecycle_msgs/srv/ChangeState', {'transition': {'id': _DEACTIVATE}}),
    ('reset the robot to home', RESET_SERVICE, 'lambda_msgs/srv/ResetSimulator',
     {'use_home': True}),
    ('acknowledge a drive trip', ACKNOWLEDGE_SERVICE, 'std_srvs/srv/Trigger', {}),
)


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
    diagnostics = [
        fl.DiagnosticsSummaryPanel(title='diagnostics', config=fl.DiagnosticsSummaryConfig(
            topic_to_render=DIAGNOSTICS_TOPIC, sort_by_level=True)),
        fl.DiagnosticsDetailPanel(title='diagnostics detail', config=fl.DiagnosticsDetailConfig(
            topic_to_render=DIAGNOSTICS_TOPIC))]
    buttons = [fl.ServiceCallPanel(title=label, config=fl.ServiceCallConfig(
        service_name=service, request_payload=json.dumps(request), button_text=label,
        editing_mode=False, timeout_seconds=30.0))
        for label, service, _, request in SERVICE_BUTTONS]
    free_call = fl.ServiceCallPanel(title='service call (lifecycle of any node: '
                                          '/<node>/change_state)',
                                    config=fl.ServiceCallConfig(editing_mode=True,
                                                                timeout_seconds=30.0))
    controls = [fl.ParametersPanel(title="nodes' parameters")] + buttons + [free_call]

    def column(panels, first: float = 1.0):
        return fl.SplitContainer(direction='column', items=[
            fl.SplitItem(proportion=first if i == 0 else 1.0, content=panel)
            for i, panel in enumerate(panels)])
    return fl.Layout(content=fl.SplitContainer(direction='row', items=[
        fl.SplitItem(proportion=1.2, content=column([three_d] + diagnostics, first=2.0)),
        fl.SplitItem(proportion=1.0, content=column(plots + [mode])),
        fl.SplitItem(proportion=0.6, content=column(controls, first=3.0))]))


def layout_json() -> str:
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
