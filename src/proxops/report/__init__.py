"""Study reports: the paper's tables beside our numbers, capture rates, and its figures."""
