"""Read the original fsactors messages back from a recording, for replay.

The recorder stores each message pickled on ``/fsactors/raw/<topic>``. Unpickling here is
restricted to fsactors classes, numpy arrays and plain builtins, so a crafted file cannot run
arbitrary code; anything else is rejected and counted like any undecodable message.
"""

from __future__ import annotations

import io
import logging
import pickle
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from fsactors.messages import Message
from fsactors.recording.recorder import RAW_ENCODING, RAW_PREFIX, ReadStats, iter_records

log = logging.getLogger("fsactors.replay_io")

_SAFE_BUILTINS = {"frozenset", "set", "tuple", "list", "dict", "complex", "float", "int",
                  "bytes", "bytearray", "bool", "str", "slice", "range"}
_NUMPY_MODULES = {"numpy", "numpy.core.multiarray", "numpy._core.multiarray",
                  "numpy.core.numeric", "numpy._core.numeric", "numpy.dtypes"}
_NUMPY_NAMES = {"ndarray", "dtype", "_reconstruct", "scalar", "_frombuffer"} | {
    n for n in dir(np.dtypes) if n.endswith("DType")}


class _SafeUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if ((module == "builtins" and name in _SAFE_BUILTINS)
                or (module in _NUMPY_MODULES and name in _NUMPY_NAMES)
                or module == "fsactors.messages"):
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refusing to load {module}.{name} from a recording")


def loads_message(data: bytes) -> Message:
    """Unpickle one recorded message (restricted); raises pickle.UnpicklingError/TypeError."""
    obj = _SafeUnpickler(io.BytesIO(data)).load()
    if not isinstance(obj, Message):
        raise TypeError(f"recorded object is a {type(obj).__name__}, not a Message")
    return obj


def read_raw(path: str | Path, topics: set[str] | None = None,
             stats: ReadStats | None = None) -> Iterator[tuple[str, float, Message]]:
    """The original messages as ``(fsactors_topic, log_time_s, Message)`` in file order.

    ``topics`` filters by fsactors topic (``node/output``). Undecodable or refused entries are
    counted in ``stats.bad`` and skipped; a file cut short by a crash reads up to its last whole
    message (``stats.truncated``).
    """
    stats = stats if stats is not None else ReadStats()
    prefix = RAW_PREFIX + "/"
    for mtopic, _, enc, t_ns, data in iter_records(path, stats):
        if enc != RAW_ENCODING or not mtopic.startswith(prefix):
            continue
        topic = mtopic[len(prefix):]
        if topics is not None and topic not in topics:
            continue
        try:
            msg = loads_message(data)
        except Exception as e:  # noqa: BLE001 - any unpickling failure is a bad record
            stats.bad += 1
            log.warning("%s: skipped a raw record on %s: %s", path, topic, e)
            continue
        yield topic, t_ns / 1e9, msg


def read_run_metadata(path: str | Path) -> dict[str, str]:
    """The ``fsactors.run`` metadata record of a recording (mission, seed, step, graph), {} if
    there is none (a file cut before it cannot happen: it is written first)."""
    from mcap.reader import NonSeekingReader

    with open(path, "rb") as f:
        try:
            for meta in NonSeekingReader(f).iter_metadata():
                if meta.name == "fsactors.run":
                    return dict(meta.metadata)
        except Exception as e:  # noqa: BLE001 - a truncated tail after the record is fine
            log.warning("%s: metadata scan stopped: %s", path, e)
    return {}


def recorded_steps(path: str | Path, topics: set[str], step_s: float
                   ) -> dict[int, list[tuple[str, Message]]]:
    """Recorded messages of ``topics`` grouped by lockstep step (log time / step), in file
    order within a step: what a replayed node emits at each step."""
    out: dict[int, list[tuple[str, Message]]] = {}
    for topic, t, msg in read_raw(path, topics=topics):
        out.setdefault(round(t / step_s), []).append((topic, msg))
    return out
