"""Simulator node of the lambda robot (hardware stand-in); physics in lambda_dynamics."""
