"""The results database and `northbench results`, as docs/ARCHITECTURE.md names them.

The implementation lives in the `bench.db` package (backend adapter, schema, store, CLI).
"""

from bench.db.backend import ResultsDBError
from bench.db.cli import main
from bench.db.store import ResultsDB, open_results_db

__all__ = ["ResultsDB", "ResultsDBError", "main", "open_results_db"]
