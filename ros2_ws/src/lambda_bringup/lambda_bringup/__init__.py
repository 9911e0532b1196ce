"""Bring-up of the lambda robot stack: parameter files, the experiment runner and its process
supervisor, the composed deployment, and the offline studies."""
