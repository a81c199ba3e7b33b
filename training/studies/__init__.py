"""The declared studies and evaluations: study files, transfer tables, estimates, comparisons."""
