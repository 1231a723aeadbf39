"""Studies over many runs: sweeps, ensembles, designs, and the runner they share."""
