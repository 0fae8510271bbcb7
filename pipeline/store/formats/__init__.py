"""The storage formats behind one interface (`storage.py`), found by name in `STORAGES`.

`parquet.py` writes `tuples.parquet` (with `row_groups.py`, its background
encoder); `mcap.py` writes `tuples.mcap` (with `proto.py`, its message, and
`mcap_chunks.py`, its vectorized reader).
"""

from pipeline.store.formats import mcap as _mcap  # noqa: F401  (registers the format)
from pipeline.store.formats import parquet as _parquet  # noqa: F401  (registers the format)
from pipeline.store.formats.storage import STORAGES, Storage

__all__ = ["STORAGES", "Storage"]
