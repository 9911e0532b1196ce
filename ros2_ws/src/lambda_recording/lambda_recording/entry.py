"""The package's executables (setup.py's console scripts), with signals taken from the first
moment (lambda_common.early)."""
from lambda_common.early import guarded

record = guarded('lambda_recording.record')
play = guarded('lambda_recording.play')
analyse = guarded('lambda_recording.analyse')
