"""Checkpoints of long flow runs: the whole evolving state in one file, written atomically, so a
run stopped at any point resumes (``--resume``) from its last complete checkpoint.

What is saved: the flow state and the network geometry the flow runs on (it changes when the
skeleton moves), the runner's step size and counters, the DEM state when a skeleton takes part,
the coupling's bookkeeping and the time series so far. The static model is rebuilt from the
config, which must be the one the checkpoint was written with (its JSON is compared, less
``output.dir``).

File format (HDF5, ``checkpoint.h5``): root attributes ``format`` (``FORMAT``), ``version``
(``VERSION``), ``meta`` (JSON: the state as a tree of tagged values whose arrays are named
datasets under ``arrays/``) and ``sha256`` (a checksum of ``meta`` and every array's dtype,
shape and bytes). Only plain values are stored: numbers, strings, lists, dicts, numpy arrays of
numbers and the pore network's fields; nothing in the file is executed. The checksum is verified
before any of it is used, so a truncated or damaged file is refused with a message.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import h5py
import numpy as np
import warp as wp

from .network import PoreNetwork
from .output import atomic_path

FORMAT = "dempore_warp checkpoint"
VERSION = 2  # 2: the DEM contact table slot-major (dem/types.py)

_FLOW_STATE = (
    "vp_liquid_mass",
    "vp_gas_mass",
    "vp_volume",
    "vp_pressure",
    "vp_saturation",
    "boundary_mass",
    "clipped_mass",
)
_FLOW_GEOMETRY = ("throat_aperture", "throat_length", "face_aperture", "face_length")


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: says which file and why."""


def _wp_arrays(obj):
    return {k: v for k, v in vars(obj).items() if isinstance(v, wp.array)}


# ----------------------------------------------------------------------------- plain-value tree
def _encode(v, arrays):
    """A JSON-able tagged tree of ``v``; numpy arrays go into ``arrays`` (name -> array)."""
    if v is None or isinstance(v, (bool, str)):
        return v
    if isinstance(v, (int, float)):
        return v
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        if v.dtype.kind not in "biuf":
            raise TypeError(f"checkpoint: array of dtype {v.dtype} is not stored")
        name = f"a{len(arrays)}"
        arrays[name] = np.ascontiguousarray(v)
        return {"a": name}
    if isinstance(v, dict):
        return {"d": [[_encode(k, arrays), _encode(x, arrays)] for k, x in v.items()]}
    if isinstance(v, list):
        return {"l": [_encode(x, arrays) for x in v]}
    if isinstance(v, tuple):
        return {"t": [_encode(x, arrays) for x in v]}
    if isinstance(v, PoreNetwork):
        return {"net": {f.name: _encode(getattr(v, f.name), arrays) for f in dataclasses.fields(v)}}
    raise TypeError(f"checkpoint: a value of type {type(v).__name__} is not stored")


def _decode(v, arrays):
    if not isinstance(v, dict):
        return v
    if len(v) != 1:
        raise ValueError("a node with several tags")
    ((tag, x),) = v.items()
    if tag == "a":
        return arrays[x]
    if tag == "d":
        return {_hashable(_decode(k, arrays)): _decode(y, arrays) for k, y in x}
    if tag == "l":
        return [_decode(y, arrays) for y in x]
    if tag == "t":
        return tuple(_decode(y, arrays) for y in x)
    if tag == "net":
        names = {f.name for f in dataclasses.fields(PoreNetwork)}
        if set(x) - names:
            raise ValueError(f"unknown pore network fields {sorted(set(x) - names)}")
        return PoreNetwork(**{k: _decode(y, arrays) for k, y in x.items()})
    raise ValueError(f"unknown tag {tag!r}")


def _hashable(k):
    if isinstance(k, (list, np.ndarray)):
        raise ValueError("a list as a mapping key")
    return k


def _checksum(meta: str, arrays: dict) -> str:
    h = hashlib.sha256(meta.encode())
    for name in sorted(arrays):
        a = arrays[name]
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def write_state(path, state: dict):
    """Write the dict ``state`` as a checkpoint file (atomically)."""
    arrays = {}
    meta = json.dumps(_encode(state, arrays))
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = FORMAT
            f.attrs["version"] = VERSION
            f.attrs["meta"] = meta
            f.attrs["sha256"] = _checksum(meta, arrays)
            g = f.create_group("arrays")
            for name, a in arrays.items():
                g.create_dataset(name, data=a)


def _text(v):
    return v.decode("utf-8") if isinstance(v, bytes) else str(v)


def read_state(path) -> dict:
    """The state dict of a checkpoint file, verified first; CheckpointError if it is not a
    checkpoint, of another version, truncated or damaged."""
    path = Path(path)
    try:
        with h5py.File(path, "r") as f:
            fmt, version = _text(f.attrs.get("format", "")), f.attrs.get("version")
            if fmt != FORMAT:
                raise CheckpointError(f"{path}: not a dempore_warp checkpoint")
            if version != VERSION:
                raise CheckpointError(f"{path}: checkpoint format version {version}, this version reads {VERSION}")
            meta, digest = _text(f.attrs["meta"]), _text(f.attrs["sha256"])
            arrays = {}
            for name, ds in f["arrays"].items():
                if not isinstance(ds, h5py.Dataset) or ds.dtype.kind not in "biuf":
                    raise CheckpointError(f"{path}: unexpected entry 'arrays/{name}'")
                arrays[name] = ds[()]
    except CheckpointError:
        raise
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise CheckpointError(f"{path}: cannot be read as a checkpoint (truncated or damaged: {exc})") from None
    if _checksum(meta, arrays) != digest:
        raise CheckpointError(f"{path}: checksum mismatch (the file is damaged)")
    try:
        state = _decode(json.loads(meta), arrays)
    except (ValueError, KeyError, TypeError) as exc:
        raise CheckpointError(f"{path}: its contents cannot be decoded ({exc})") from None
    if not isinstance(state, dict) or "config" not in state:
        raise CheckpointError(f"{path}: no run state inside")
    return state


class Checkpointer:
    def __init__(self, path, config_text, resume=False, log=print, packing=None):
        """``packing``: the specimen's fingerprint (specimen.fingerprint), compared on resume: one
        config generates another packing on a CPU whose BLAS picks other kernels (blas.py)."""
        self.path, self.config_text, self.log, self.packing = Path(path), config_text, log, packing
        self.data = None
        if resume:
            if not self.path.exists():
                older = self.path.with_name("checkpoint.pkl")
                hint = (
                    (f" ({older} is of an older format, which is not read: run without --resume to start over)")
                    if older.exists()
                    else ""
                )
                raise ValueError(f"--resume: no checkpoint at {self.path}{hint}")
            try:
                self.data = read_state(self.path)
            except CheckpointError as e:
                raise ValueError(f"--resume: {e}; run without --resume to start over") from None
            if self.data["config"] != config_text:
                raise ValueError(
                    f"--resume: {self.path} was written with another config; run without --resume "
                    f"or restore that config"
                )
            saved = self.data.get("packing")
            if packing is not None and saved is not None and saved != packing:
                raise ValueError(
                    f"--resume: {self.path} was written for the specimen with fingerprint {saved}, but "
                    f"this config gives {packing} here (a generated packing follows the machine's BLAS "
                    f"kernels, docs/reproducibility.md); resume where it was written, or write the "
                    f"packing there with 'python -m dempore_warp specimen' and load it by specimen.file"
                )

    @property
    def resumed(self):
        return self.data is not None

    def save(self, cf, k, curve, maps, stats, ml0):
        fd, fm, r = cf.fd, cf.fm, cf.runner
        data = {
            "config": self.config_text,
            "packing": self.packing,
            "k": k,
            "curve": curve,
            "maps": maps,
            "stats": stats,
            "ml0": ml0,
            "net": cf.net,
            "counters": cf.counters,
            "steps": cf.steps,
            "retries": cf.retries,
            "dt": r.dt,
            "flow": {a: getattr(fd, a).numpy().copy() for a in _FLOW_STATE},
            "geometry": {a: getattr(fm, a).numpy().copy() for a in _FLOW_GEOMETRY},
            "flow_scalars": (fd.initial_mass, fd.step, fd.time),
            "wet": getattr(r.r, "wet", None),
            "warm_history": getattr(r.r, "warm_history", None),
            "last_dt": getattr(r.r, "last_dt", None),
        }
        if cf.skel is not None:
            d = cf.skel.d
            data["dem"] = {k: v.numpy().copy() for k, v in _wp_arrays(d).items()}
            data["dem_scalars"] = (d.step, d.time, dict(d.counters))
            data["coupling"] = (cf._mesh_x, cf._broken, cf._dem_t0)
        write_state(self.path, data)
        self.log(f"checkpoint: {self.path} (t = {fd.time:.4g} s, sample {k})")

    def restore(self, cf):
        """Put the saved state into a freshly built CoupledFlow; returns (k, curve, maps, stats, ml0)."""
        data = self.data
        if cf.skel is not None and "dem" in data:
            d = cf.skel.d
            for k, v in _wp_arrays(d).items():
                if k in data["dem"]:
                    v.assign(data["dem"][k])
            d.step, d.time, d.counters = data["dem_scalars"]
        cf.start(net=data["net"])
        for a in _FLOW_STATE:
            v = np.asarray(data["flow"][a])
            if a == "boundary_mass" and len(v) < cf.fd.boundary_mass.shape[0]:  # totals only: no sides
                v = np.concatenate([v, np.zeros(cf.fd.boundary_mass.shape[0] - len(v))])
            getattr(cf.fd, a).assign(v)
        for a in _FLOW_GEOMETRY:
            getattr(cf.fm, a).assign(data["geometry"][a])
        cf.fd.initial_mass, cf.fd.step, cf.fd.time = data["flow_scalars"]
        cf.runner = cf.make_runner(cf.fm, cf.fd, dt_init=data["dt"])
        if data["wet"] is not None:
            cf.runner.r.wet = np.asarray(data["wet"])
        if data.get("warm_history") is not None:
            cf.runner.r.warm_history = data["warm_history"]
        if data.get("last_dt") is not None:
            cf.runner.r.last_dt = data["last_dt"]
        cf._steps0, cf._retries0 = data["steps"] - cf.runner.steps, data["retries"] - cf.runner.retries
        cf.counters = data["counters"]
        if cf.skel is not None and "coupling" in data:
            cf._mesh_x, cf._broken, cf._dem_t0 = data["coupling"]
        return data["k"], data["curve"], data["maps"], data["stats"], data["ml0"]

    def finish(self):
        """The run completed: its checkpoint is no longer needed."""
        if self.path.exists():
            self.path.unlink()
