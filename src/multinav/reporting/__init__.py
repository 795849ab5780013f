"""The report: our results beside the paper's tables, and the figures."""
