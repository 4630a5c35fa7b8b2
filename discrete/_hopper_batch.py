"""Vectorised body read-out through :mod:`pymunk.batch`, robust to the 7.3 -> 7.4 layout change.

``pymunk.batch`` packs the selected fields of every body of a space into one float buffer and
(``BODY_ID``) one integer buffer. The packing order of combined float fields changed between
pymunk 7.3.1 (``POSITION, ANGLE, ...``: flag-bit order) and 7.4.0 (``ANGLE, POSITION, ...``, queried
with ``pymunk.batch.get_body_layout``). :func:`body_layout` takes the offsets from pymunk where it
offers them (7.4) and from the known 7.3 order otherwise, then *verifies* them on a throwaway space
with a body set to sentinel values, so a future change fails loudly (:class:`BatchLayoutError`)
instead of silently swapping x and the angle.

:class:`BodyReader` maps rows to the caller's body slots once via ``BODY_ID`` (the static body's
row, returned when it carries shapes, is dropped) and remaps only when the row ids change (bodies
added or removed change the native order).
"""
from __future__ import annotations

from functools import lru_cache
from typing import Sequence

import numpy as np
import pymunk
import pymunk.batch as pb

__all__ = ["BatchLayoutError", "FIELD_SIZES", "body_layout", "verify_layout", "BodyReader"]

F = pb.BodyFields

# Scalar size of every float field; BODY_ID lives in the integer buffer.
FIELD_SIZES: dict[str, int] = {
    "POSITION": 2, "ANGLE": 1, "VELOCITY": 2, "ANGULAR_VELOCITY": 1, "FORCE": 2, "TORQUE": 1,
}
# pymunk 7.3.x packs float fields in flag-bit order (measured: POSITION|ANGLE = [x, y, angle]).
_ORDER_73 = ("POSITION", "ANGLE", "VELOCITY", "ANGULAR_VELOCITY", "FORCE", "TORQUE")

# Sentinel values written to a probe body (distinct, exactly representable).
_SENTINEL = {
    "POSITION": (1234.5, -678.25), "ANGLE": (0.375,), "VELOCITY": (11.125, -22.75),
    "ANGULAR_VELOCITY": (5.0625,), "FORCE": (-3.5, 7.25), "TORQUE": (0.8125,),
}


class BatchLayoutError(RuntimeError):
    """pymunk.batch packs fields differently from what this module knows (a new pymunk version)."""


def _names(flags: pb.BodyFields) -> list[str]:
    return [n for n in _ORDER_73 if getattr(F, n) in flags]


def _layout_raw(flags: pb.BodyFields) -> tuple[dict[str, int], int]:
    names = _names(flags)
    if hasattr(pb, "get_body_layout"):  # pymunk >= 7.4 documents its packing
        lay = pb.get_body_layout(flags)
        offsets = {n: int(lay[getattr(F, n)][0]) for n in names}
        return offsets, int(lay.float_stride)
    offsets, o = {}, 0
    for n in names:
        offsets[n] = o
        o += FIELD_SIZES[n]
    return offsets, o


def verify_layout(flags: pb.BodyFields, offsets: dict[str, int], stride: int) -> None:
    """Check ``offsets`` on a one-body probe space set to sentinel values; raise :class:`BatchLayoutError`."""
    space = pymunk.Space()
    body = pymunk.Body(1.0, 1.0)
    space.add(body, pymunk.Circle(body, 0.5))
    body.position = _SENTINEL["POSITION"]
    body.angle = _SENTINEL["ANGLE"][0]
    body.velocity = _SENTINEL["VELOCITY"]
    body.angular_velocity = _SENTINEL["ANGULAR_VELOCITY"][0]
    body.force = _SENTINEL["FORCE"]
    body.torque = _SENTINEL["TORQUE"][0]
    buf = pb.Buffer()
    pb.get_space_bodies(space, flags | F.BODY_ID, buf)
    row = np.frombuffer(buf.float_buf(), np.float64)
    ids = np.frombuffer(buf.int_buf(), np.uintp)
    where = f"pymunk {pymunk.version} batch layout for {flags}"
    if row.size != stride or ids.size != 1 or int(ids[0]) != body.id:
        raise BatchLayoutError(f"{where}: expected one record of {stride} floats with the probe's id, "
                               f"got {row.size} floats and ids {ids.tolist()}")
    for n, o in offsets.items():
        got = tuple(row[o:o + FIELD_SIZES[n]])
        if got != _SENTINEL[n]:
            raise BatchLayoutError(f"{where}: field {n} at float offset {o} reads {got}, expected "
                                   f"{_SENTINEL[n]}; full record {row.tolist()}. The packing changed: "
                                   "update discrete/_hopper_batch.py")


@lru_cache(maxsize=None)
def body_layout(flags: pb.BodyFields) -> tuple[dict[str, int], int]:
    """Float offsets by field name and the float stride for ``flags``, verified (cached per flags)."""
    offsets, stride = _layout_raw(flags)
    verify_layout(flags, offsets, stride)
    return offsets, stride


class BodyReader:
    """Read positions and velocities of a fixed list of bodies ("slots") in one batch call.

    ``read()`` fills ``pos`` and ``vel`` (shape (n_slots, 2), slot order) for the bodies that are in
    the space and returns the boolean mask of those present; rows of absent bodies keep their last
    values. The row -> slot map is rebuilt only when the row ids change.
    """

    FLAGS = F.POSITION | F.VELOCITY
    _READ = F.POSITION | F.VELOCITY | F.BODY_ID  # built once: Flag arithmetic costs ~1 us a call

    def __init__(self, space: pymunk.Space, bodies: Sequence[pymunk.Body]):
        self.space = space
        offsets, self.stride = body_layout(self.FLAGS)
        self.po = offsets["POSITION"]
        self.vo = offsets["VELOCITY"]
        self.buf = pb.Buffer()
        ids = np.array([b.id for b in bodies], dtype=np.uintp)
        self._sorter = np.argsort(ids, kind="stable")
        self._sorted_ids = ids[self._sorter]
        self.sorter, self.sorted_ids = self._sorter, self._sorted_ids  # for compiled id look-ups
        n = len(bodies)
        self.pos = np.zeros((n, 2))
        self.vel = np.zeros((n, 2))
        self.present = np.zeros(n, dtype=bool)
        self._row_ids = np.zeros(0, dtype=np.uintp)
        self._rows = np.zeros(0, dtype=np.intp)
        self._slots = np.zeros(0, dtype=np.intp)
        self._fast: slice | None = None
        self._row_bytes = b""
        self.remaps = 0

    def _remap(self, ids: np.ndarray) -> None:
        k = np.searchsorted(self._sorted_ids, ids)
        k_clip = np.minimum(k, self._sorted_ids.size - 1)
        known = self._sorted_ids[k_clip] == ids  # drops the static body and any foreign body
        self._rows = np.flatnonzero(known)
        self._slots = self._sorter[k_clip[known]]
        self._row_ids = ids.copy()
        # common case: the rows are the slots in order (the static body's row, if any, first or
        # last): plain slices instead of fancy indexing
        self._fast = None
        n = self._sorted_ids.size
        if self._rows.size == n and np.array_equal(self._slots, np.arange(n)) and \
                self._rows[-1] - self._rows[0] == n - 1:
            self._fast = slice(int(self._rows[0]), int(self._rows[0]) + n)
        self.present[:] = False
        self.present[self._slots] = True
        self.remaps += 1

    def slots_of(self, ids: np.ndarray) -> np.ndarray:
        """Slot of each body id; -1 for ids that are not slots (the static body)."""
        k = np.minimum(np.searchsorted(self._sorted_ids, ids), self._sorted_ids.size - 1)
        return np.where(self._sorted_ids[k] == ids, self._sorter[k], -1)

    def read(self) -> np.ndarray:
        buf = self.buf
        buf.clear()
        pb.get_space_bodies(self.space, self._READ, buf)
        raw = buf.int_buf()
        if raw != self._row_bytes:  # a memcmp: rows unchanged is the common case
            ids = np.frombuffer(raw, np.uintp)
            self._remap(ids)
            self._row_bytes = bytes(raw)
        rec = np.frombuffer(buf.float_buf(), np.float64).reshape(-1, self.stride)
        if self._fast is not None:
            rec = rec[self._fast]
            self.pos[:] = rec[:, self.po:self.po + 2]
            self.vel[:] = rec[:, self.vo:self.vo + 2]
        else:
            rec = rec[self._rows]
            self.pos[self._slots] = rec[:, self.po:self.po + 2]
            self.vel[self._slots] = rec[:, self.vo:self.vo + 2]
        return self.present


def contact_pairs(space: pymunk.Space, buf: pb.Buffer | None = None) -> np.ndarray:
    """Body ids (n, 2) of the space's arbiters, cached ones included (pymunk iterates its arbiter
    cache, which keeps pairs for ``collision_persistence`` steps after they separate).

    The ids are symmetric in A and B, so only the record stride (two ints) matters, not their order.
    A pymunk arbiter's own contact distance is recomputed from the bodies' *current* positions and
    its stored contact offsets, so it is meaningless for a teleported body (notes 1.4, artifact (a));
    callers compute overlaps from positions instead.
    """
    buf = buf or pb.Buffer()
    buf.clear()
    pb.get_space_arbiters(space, pb.ArbiterFields.BODY_A_ID | pb.ArbiterFields.BODY_B_ID, buf)
    ids = np.frombuffer(buf.int_buf(), np.uintp)
    if ids.size % 2:
        raise BatchLayoutError(f"pymunk {pymunk.version}: arbiter BODY_A_ID|BODY_B_ID gave {ids.size} ints, "
                               "expected two per arbiter")
    return ids.reshape(-1, 2)


def min_contact_distance(space: pymunk.Space, buf: pb.Buffer | None = None) -> float:
    """Smallest contact distance (negative = overlap) over the space's arbiters; +inf without contacts.

    Disk-disk and disk-segment contacts have one contact point, so ``DISTANCE_1`` alone is complete
    and a single float field has no packing order to get wrong.
    """
    buf = buf or pb.Buffer()
    buf.clear()
    pb.get_space_arbiters(space, pb.ArbiterFields.DISTANCE_1, buf)
    d = np.frombuffer(buf.float_buf(), np.float64)
    return float(d.min()) if d.size else float("inf")


__all__ += ["min_contact_distance", "contact_pairs"]
