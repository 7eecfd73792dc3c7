"""Analysis as pure functions over models and results: metrics, the note's claims, regions of
attraction, the physical limit, robustness, tuning and comparison."""
