"""Recording and replay of runs as MCAP files in rosbag2's layout (``record``, ``play``,
``mcap_writer``), and the analysis of a recording without ROS (``mcap_reader``: the file's own
schemas): metrics and loop statistics (``run_analysis``), the report's figures (``report``),
tables (``export``) and the command (``analyse``)."""
