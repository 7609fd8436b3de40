"""Studies: the truncation study, method comparisons and the paper's figures."""
