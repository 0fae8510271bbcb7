"""Datasets of `(s, a, r, s')` tuples: one folder, a manifest, the same tuples as Parquet and as MCAP.

    from pipeline.store import DatasetWriter, Recorder, RunInfo, open_dataset

See `writer.py` for recording, `dataset.py` for reading, `formats/` for the
format interface and its Parquet and MCAP storages, `minari/` for Minari
import and export, `inspect.py` and `verify.py` for inspect, verify, repair
and convert.
"""

from pipeline.store.dataset import Dataset, open_dataset
from pipeline.store.formats import STORAGES, Storage
from pipeline.store.manifest import FileEntry, Manifest, Session
from pipeline.store.schema import SCHEMA_VERSION, DatasetError, EpisodeIndex, TupleArrays
from pipeline.store.writer import FORMATS, DatasetWriter, Recorder, RunInfo

__all__ = [
    "FORMATS",
    "SCHEMA_VERSION",
    "STORAGES",
    "Dataset",
    "DatasetError",
    "DatasetWriter",
    "EpisodeIndex",
    "FileEntry",
    "Manifest",
    "Recorder",
    "RunInfo",
    "Session",
    "Storage",
    "TupleArrays",
    "open_dataset",
]
