"""fddflight.store: the results folder ``results/<name>/`` (see ``docs/store.md``).

Imports only the scenario package, the standard library, pyarrow, numpy and fsspec
(for a store on an object store, ``s3://bucket/prefix``: ``fddflight.store._fs``). Workers
use the module-level writers (:func:`write_trace`, :func:`write_record`) with nothing
but the store's path; the campaign's parent uses :class:`Store`.
"""

from fddflight.store._atomic import clean_temp_files, pid_alive, sync_filesystem
from fddflight.store._fs import Location, ObjectPath, is_remote, location, mirror_dir
from fddflight.store._fs import write_bytes_atomic as atomic_write_bytes
from fddflight.store._fs import write_with as atomic_write_with
from fddflight.store.errors import ObjectStoreError
from fddflight.store.integrity import (
    CHECKSUM_KEY,
    DiskFull,
    TraceCorrupt,
    WritebackFailed,
    as_disk_full,
    check_out_dir,
    flight_condition,
    run_label,
)
from fddflight.store.records import (
    NONDETERMINISTIC_COLUMNS,
    STATUSES,
    consolidate,
    find_record,
    flatten,
    iter_records,
    parse_record,
    record_path,
    write_record,
)
from fddflight.store.store import (
    RETRY_STATUSES,
    BadRun,
    CorruptStore,
    ScenarioMismatch,
    Store,
    StoreError,
    StoreInUse,
    StoreStatus,
    Verification,
    software_versions,
)
from fddflight.store.traces import (
    KEY_COLUMNS,
    TraceError,
    canonical_json,
    read_columns,
    read_trace,
    read_verified,
    trace_metadata,
    trace_path,
    write_trace,
)

__all__ = [
    "CHECKSUM_KEY",
    "KEY_COLUMNS",
    "NONDETERMINISTIC_COLUMNS",
    "RETRY_STATUSES",
    "STATUSES",
    "BadRun",
    "CorruptStore",
    "DiskFull",
    "Location",
    "ObjectPath",
    "ObjectStoreError",
    "ScenarioMismatch",
    "Store",
    "StoreError",
    "StoreInUse",
    "StoreStatus",
    "TraceCorrupt",
    "WritebackFailed",
    "TraceError",
    "Verification",
    "as_disk_full",
    "check_out_dir",
    "flight_condition",
    "run_label",
    "read_verified",
    "atomic_write_bytes",
    "atomic_write_with",
    "canonical_json",
    "clean_temp_files",
    "consolidate",
    "find_record",
    "flatten",
    "is_remote",
    "location",
    "mirror_dir",
    "pid_alive",
    "iter_records",
    "parse_record",
    "read_columns",
    "read_trace",
    "record_path",
    "software_versions",
    "sync_filesystem",
    "trace_metadata",
    "trace_path",
    "write_record",
    "write_trace",
]
