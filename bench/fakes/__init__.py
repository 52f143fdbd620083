"""In-memory instruments for the procedure: a north finder and a rate table that implement
`bench.instruments`' Protocols without a port, a socket or a thread (python-can's virtual
bus, labgrid's fake drivers), fast, seeded and with scriptable faults.

`table.FakeRateTable` holds the table's angles; `northfinder.FakeNorthFinder` gives RAW from
the forward model (`bench.model`) at its case attitude on that table (`bench.attitude`) and
answers with ICD part C in float32 on that RAW, so what the bench recomputes and judges is
independent of the fake's bookkeeping.
"""

from bench.fakes.northfinder import FakeNorthFinder, Fault, UnitConfig
from bench.fakes.table import FakeRateTable, TableConfig

__all__ = ["FakeNorthFinder", "FakeRateTable", "Fault", "TableConfig", "UnitConfig"]
