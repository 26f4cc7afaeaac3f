"""One module per study, each runnable as `python -m experiments.NAME`."""
