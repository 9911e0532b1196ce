"""Bring-up of the lambda robot stack: parameter files, experiments, recording, reports."""
