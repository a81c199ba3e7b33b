"""Everything that writes a table, a figure or a REPORT.md from the data the studies return."""
