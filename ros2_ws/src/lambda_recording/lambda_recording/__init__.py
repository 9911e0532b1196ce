"""Recording and replay of runs as MCAP files in rosbag2's layout (``record``, ``play``,
``mcap_writer``), and metrics and loop statistics computed from a recording
(``run_analysis``)."""
