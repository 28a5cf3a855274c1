"""The resumable store of a study directory.

- ``DIR/scenarios/<chunk>.json``: the results of one chunk, written once, atomically, when
  the chunk finishes (one write per chunk). ``<chunk>`` hashes the chunk's scenario hashes,
  so a chunk is either stored whole or not at all: a run killed mid-chunk re-runs that
  chunk with the same scenarios, which gives bit-identical results.
- ``DIR/designs/<hash>.h5`` (a solved design) or ``<hash>.failed.json`` (its failure).

Results are keyed by the hash of each scenario's whole spec and of the code fingerprint
(:func:`code_fingerprint`), so changed code is never served stale results.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
from collections import OrderedDict
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import InputError
from .expand import Scenario, design_hash

CHUNK_FORMAT = "pfctl-sweep-chunk/1"


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """sha256 of the source of the pfctl package: cached designs and scenario results are
    keyed by it too, so that a change of the code never reuses a stale result."""
    h = hashlib.sha256(__version__.encode())
    root = Path(__file__).resolve().parents[1]
    for f in sorted(root.rglob("*.py")):
        h.update(str(f.relative_to(root)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _read_json(path: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def json_value(v):
    """A result or value as JSON stores it (numpy scalars as Python, non-finite as None)."""
    if isinstance(v, (np.floating, np.integer)):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def chunk_key(hashes) -> str:
    """The name of the chunk file of these scenario hashes (in order)."""
    return hashlib.sha256(",".join(hashes).encode()).hexdigest()[:16]


def spec_yaml(spec) -> str:
    """The spec as YAML text that :func:`pfctl.io.yamlspec.parse_spec_text` reads back."""
    import yaml

    return yaml.safe_dump(spec.model_dump(mode="json"), sort_keys=False)


class ResultStore:
    """Scenario results and designs of one study directory ``out``."""

    def __init__(self, out: Path, code: str, cache_chunks: int = 64):
        self.out = Path(out)
        self.code = code
        self._where: dict[str, str] = {}
        """Scenario hash -> chunk key of the file holding its result."""
        self._cache: OrderedDict[str, dict] = OrderedDict()
        self._cache_size = cache_chunks
        self._load_index()

    @property
    def scenarios(self) -> Path:
        return self.out / "scenarios"

    def _load_index(self) -> None:
        if not self.scenarios.is_dir():
            return
        for f in sorted(self.scenarios.glob("*.json")):
            d = _read_json(f)
            if not (isinstance(d, dict) and d.get("format") == CHUNK_FORMAT
                    and d.get("chunk") == f.stem and isinstance(d.get("records"), list)):
                continue
            for rec in d["records"]:
                if isinstance(rec, dict) and isinstance(rec.get("result"), dict) \
                        and isinstance(rec.get("scenario"), str):
                    self._where[rec["scenario"]] = f.stem

    def done(self) -> set[str]:
        """Hashes of the scenarios with a stored result."""
        return set(self._where)

    def __contains__(self, scenario_hash: str) -> bool:
        return scenario_hash in self._where

    def put(self, pairs: list[tuple[Scenario, dict]]) -> None:
        """Store the results of one chunk: one atomic file write."""
        from ..io.hdf5 import write_text_atomic

        key = chunk_key([sc.hash for sc, _ in pairs])
        records = [{"scenario": sc.hash, "index": sc.index, "design": sc.design,
                    "values": {k: json_value(v) for k, v in sc.values.items()},
                    "result": {k: json_value(v) for k, v in res.items()}}
                   for sc, res in pairs]
        doc = {"format": CHUNK_FORMAT, "chunk": key, "pfctl_version": __version__,
               "records": records}
        write_text_atomic(self.scenarios / f"{key}.json",
                          json.dumps(doc, separators=(",", ":"), default=list))
        for sc, _ in pairs:
            self._where[sc.hash] = key

    def get(self, scenario_hash: str) -> dict:
        """The stored record (scenario, index, design, values, result) of a scenario."""
        key = self._where[scenario_hash]
        recs = self._cache.get(key)
        if recs is None:
            d = _read_json(self.scenarios / f"{key}.json")
            if not isinstance(d, dict):
                raise InputError(f"{self.scenarios / key}.json: unreadable (rerun the sweep)")
            recs = {r["scenario"]: r for r in d["records"]}
            self._cache[key] = recs
            if len(self._cache) > self._cache_size:
                self._cache.popitem(last=False)
        else:
            self._cache.move_to_end(key)
        return recs[scenario_hash]

    def cached_design(self, dh: str):
        """``(Design, None)``, ``(None, failure)`` or None when not cached (or unreadable)."""
        from ..io import hdf5
        from ..io.yamlspec import parse_spec_text

        h5 = self.out / "designs" / f"{dh}.h5"
        if h5.exists():
            try:
                d, text = hdf5.read_design(h5)
                if design_hash(parse_spec_text(text), self.code) == dh:
                    return d, None
            except InputError:
                pass
        fail = _read_json(self.out / "designs" / f"{dh}.failed.json")
        if isinstance(fail, dict) and fail.get("design") == dh:
            return None, (fail.get("status", "infeasible"), fail.get("reason", ""))
        return None

    def roundtrip_design(self, dh: str, spec, design):
        """``design`` as :meth:`put_design` would give it back (written and read), without
        storing it: a synthesis whose envelope level is still being searched."""
        from ..io import hdf5

        target = self.out / "designs" / f"{dh}.synthesis.h5"
        try:
            hdf5.write_design(target, design, spec_yaml(spec))
            return hdf5.read_design(target)[0]
        finally:
            target.unlink(missing_ok=True)

    def put_design(self, dh: str, spec, design, failure):
        """Store a design (returned as read back: every scenario uses the stored design)
        or its failure (returns None)."""
        from ..io import hdf5

        if design is not None:
            target = self.out / "designs" / f"{dh}.h5"
            hdf5.write_design(target, design, spec_yaml(spec))
            d, _ = hdf5.read_design(target)
            return d
        hdf5.write_text_atomic(self.out / "designs" / f"{dh}.failed.json", json.dumps(
            {"design": dh, "status": failure[0], "reason": failure[1]}, indent=1))
        return None
