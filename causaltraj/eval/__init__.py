"""Experiment runners: throughput, robustness, generalisation, efficiency, ablations."""
