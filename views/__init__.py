"""Views on recordings: the rerun viewer (time series, XY paths, bounds) and the HTML report."""
