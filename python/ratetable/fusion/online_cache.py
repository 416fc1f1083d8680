"""Laws and fusion blocks shared between :class:`~ratetable.fusion.online.FusedRateEstimator` runs.

The laws (by the sensor estimator's value: its type and compared dataclass
fields, built-in estimators only; a user's estimator keeps per-instance
laws) are shared by the process, the blocks (by method, gate, options and
their laws' keys) by the thread (``SHARED_LAWS``, ``SHARED_BLOCKS``): a
campaign's runs in one worker, or a benchmark's repeats, build each once.
Equal keys give equal laws and blocks, so sharing changes no estimate.  The
Python hot path and the C path (:mod:`ratetable.fusion.online_native`)
both build through :func:`shared_law` and :func:`shared_block`.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from collections import OrderedDict
from types import SimpleNamespace

from ratetable.estimators.base import COARSE
from ratetable.fusion import make_fusion
from ratetable.fusion.model import SensorModel

__all__ = ["SHARED_LAWS", "SHARED_BLOCKS", "shared_law", "shared_block", "value_id"]

#: Laws and fusion blocks shared between the estimators of one thread (a campaign's runs in a worker, a
#: benchmark's repeats): at most this many of each (laws: cleared when full; blocks: oldest dropped).
SHARED_LAWS = 100_000
SHARED_BLOCKS = 4096
_SHARED = threading.local()
#: Laws (immutable) and the small ints standing for estimator value keys are shared by the process.
_LAWS: dict = {}
_IDS: dict = {}
_IDS_LOCK = threading.Lock()


def _shared():
    """The shared caches: ``laws`` and ``ids`` of the process, ``blocks`` of this thread (a block's
    one-sample buffers are not for two threads at once)."""
    sh = getattr(_SHARED, "caches", None)
    if sh is None:
        sh = _SHARED.caches = SimpleNamespace(laws=_LAWS, blocks=OrderedDict(), ids=_IDS)
    return sh


def _hashable(v):
    try:
        hash(v)
    except TypeError:
        return None
    return v


def _value_key(e):
    """A hashable key of a built-in sensor estimator's value (type and compared dataclass fields: what its
    laws depend on), or None (not a built-in dataclass, or an unhashable field): its laws are then not
    shared between runs."""
    if not (dataclasses.is_dataclass(e) and type(e).__module__.startswith("ratetable.estimators.")):
        return None
    return _hashable((type(e), tuple((f.name, getattr(e, f.name)) for f in dataclasses.fields(e) if f.compare)))


def value_id(e):
    """A small int standing for sensor estimator ``e``'s value key (cheap to hash in the caches' keys), or None:
    its laws are not shared."""
    vk = _value_key(e)
    if vk is None:
        return None
    with _IDS_LOCK:
        return _shared().ids.setdefault(vk, len(_IDS))


def shared_law(est, name: str, key, width: int) -> tuple:
    """Model and std of ``est``'s sensor ``name``'s law at the centre of bin ``key`` (``width`` fine bins):
    the process's shared one, or built; kept in ``est._laws`` too."""
    ek = est._ekeys[name]
    if ek is not None:
        hit = _shared().laws.get((ek, key, width))
        if hit is not None:
            est._laws[(name, key, width)] = hit
            return hit
    e = est._by_name[name]
    model = SensorModel(name, e.law_at(key, width), kind=e.kind)
    hit = est._laws[(name, key, width)] = (model, math.sqrt(float(model.law.var())))
    if ek is not None:
        laws = _shared().laws
        if len(laws) >= SHARED_LAWS:
            laws.clear()
        laws[(ek, key, width)] = hit
    return hit


def shared_block(est, key: tuple):
    """The fusion block of ``key`` (``((sensor, coarse key), ...)``) for ``est``: the thread's shared one, or
    built."""
    skey = blk = None
    if est._opts_key is not None and all(est._ekeys[name] is not None for name, _ in key):
        skey = (est.method, est.gate, est._opts_key, tuple((est._ekeys[name], k) for name, k in key))
        blk = _shared().blocks.get(skey)
    if blk is None:
        models = [est._law(name, k, COARSE)[0] for name, k in key]
        blk = make_fusion(est.method, models, gate=est.gate, **est.fusion_options)
        if skey is not None:
            shared = _shared().blocks
            shared[skey] = blk
            if len(shared) > SHARED_BLOCKS:
                shared.popitem(last=False)
    return blk
