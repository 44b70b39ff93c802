"""`ppad ablate`: the paper's ablation tables (Tables 4-6) trained and evaluated row by row."""
