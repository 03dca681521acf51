"""Writers of the studies' results: summary.json, report.md and figures from a study's result."""
