"""Grading one submission: the pipeline, the probes, the checks, the report."""
