"""The adapter layer between the libraries and ROS: every message a node fills from a library's
result, or reads into one, is converted here (``robot``: the robot's sensors, ground truth,
joint states, markers, diagnostics, loop statistics; ``controller``: the controller's status,
estimate and reference chunks; ``frames``: /tf; ``provenance``: what a node runs with, latched;
``lambda_common.cdr``: the 1 kHz messages as CDR bytes). Node
packages depend on the libraries and on this layer, never on each other."""
