"""Analysis of sweep results: the dataset and its statistics, the report (RESULTS.md), figures, the ``results`` command."""
