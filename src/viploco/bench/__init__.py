"""Benchmarks of the hot paths (env step, depth rendering, planner), used by ``viploco-bench``."""
