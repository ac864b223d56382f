"""The canonical-forms benchmark (bench/run.py), split by job."""
