"""Analysis of finished trials: statistics, learning-curve plots and the generated reports."""
