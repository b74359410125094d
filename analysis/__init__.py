"""pandas analysis of run folders: Table 1 from any run, comparisons, figures, reports."""
