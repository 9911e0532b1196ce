"""The package's executables (setup.py's console scripts), with signals taken from the first
moment (lambda_common.early)."""
from lambda_common.early import guarded

experiment = guarded('lambda_bringup.experiment')
composed = guarded('lambda_bringup.composed')
live_view = guarded('lambda_bringup.live_view')
