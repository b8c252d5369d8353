"""Studies and benchmarks built on the library: each reads and runs the library, nothing in the
library imports them. ``python -m sim.studies.confirm``: the confirmatory reproduction
(docs/reproduction.md)."""
