"""The paper's 2x2 within-subjects study: running it (runner) and analysing it (statistics)."""
