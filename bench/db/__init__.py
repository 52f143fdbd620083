"""Results database (SQLite or PostgreSQL): every run, unit, measurement, check, calibration."""

from bench.db.backend import ResultsDBError
from bench.db.store import ResultsDB, open_results_db

__all__ = ["ResultsDB", "ResultsDBError", "open_results_db"]
