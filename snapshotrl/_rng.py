"""Reading and writing a numpy PCG64 generator's state as 40 bytes, fast.

Gymnasium envs draw their reset noise from ``env.unwrapped.np_random``, a PCG64 ``Generator``.
``bit_generator.state`` builds a dict of 128-bit Python ints on every read and parses one on
every write: about 3 µs each way, a few percent of a Hopper step on its own. The PCG64 state
is 40 bytes of plain memory, so we read and write it through ctypes arrays laid over it (about
0.5 µs each way). The arrays are checked against ``bit_generator.state`` when they are made;
if the layout is not the expected one (another numpy build), the dict path is used instead.

Encoding (both paths): five native-endian uint64 words,
``[state_lo, state_hi, inc_lo, inc_hi, has_uint32 | uinteger << 32]``.
"""

from __future__ import annotations

import ctypes
import struct
import sys

import numpy as np

from .errors import UnsupportedEnvError

RNG_WORDS = 5
RNG_BYTES = 8 * RNG_WORDS
_MASK64 = (1 << 64) - 1
_WORDS = struct.Struct("=5Q")


def _encode(state: dict) -> bytes:
    inner = state["state"]
    return _WORDS.pack(
        inner["state"] & _MASK64,
        inner["state"] >> 64,
        inner["inc"] & _MASK64,
        inner["inc"] >> 64,
        int(state["has_uint32"]) | (int(state["uinteger"]) << 32),
    )


def _decode(data: bytes) -> dict:
    w = _WORDS.unpack(data)
    return {
        "bit_generator": "PCG64",
        "state": {"state": w[0] | (w[1] << 64), "inc": w[2] | (w[3] << 64)},
        "has_uint32": w[4] & 0xFFFFFFFF,
        "uinteger": w[4] >> 32,
    }


def _views(bit_generator: np.random.PCG64):
    address = bit_generator.ctypes.state_address  # struct {pcg64_random_t *; int; uint32}
    pcg_address = ctypes.c_void_p.from_address(address).value  # struct {u128 state, inc}
    words = (ctypes.c_uint64 * 4).from_address(pcg_address)
    flags = (ctypes.c_uint64 * 1).from_address(address + 8)
    return words, flags


_LAYOUT_KNOWN: bool | None = None


def _layout_is_known() -> bool:
    """Whether numpy's PCG64 struct is laid out as assumed, checked once on a throwaway one.

    Only on 64-bit little-endian builds, and with the flags made non-zero first (a 32-bit
    draw), so that a matching read is not a coincidence of zeros. Writing is checked too.
    """
    global _LAYOUT_KNOWN
    if _LAYOUT_KNOWN is None:
        _LAYOUT_KNOWN = False
        if ctypes.sizeof(ctypes.c_void_p) == 8 and sys.byteorder == "little":
            try:
                probe = np.random.PCG64(20261214)
                np.random.Generator(probe).integers(0, 2**32, dtype=np.uint32)  # sets has_uint32
                words, flags = _views(probe)
                read_ok = bytes(words) + bytes(flags) == _encode(probe.state)
                other = np.random.PCG64(7)
                other_words, other_flags = _views(other)
                other_words[:], other_flags[0] = list(words), flags[0]
                _LAYOUT_KNOWN = read_ok and other.state == probe.state
            except (AttributeError, TypeError, ValueError):  # pragma: no cover - exotic builds
                pass
    return _LAYOUT_KNOWN


class GeneratorState:
    """Get/set the state of one ``np.random.Generator`` as 40 bytes."""

    def __init__(self, generator: np.random.Generator, owner: str) -> None:
        bit_generator = generator.bit_generator
        if type(bit_generator).__name__ != "PCG64":
            raise UnsupportedEnvError(
                f"{owner}: np_random uses {type(bit_generator).__name__}; snapshotrl stores PCG64 "
                "states (gymnasium's default). Seed the env with env.reset(seed=...) to get one."
            )
        # Holding the generator keeps the memory the arrays lie over alive, and lets the
        # caller check by identity that the env still uses this generator.
        self.generator = generator
        self._bit_generator = bit_generator
        self._words = self._flags = None
        if _layout_is_known():
            self._words, self._flags = _views(bit_generator)

    @property
    def fast(self) -> bool:
        return self._words is not None

    def get(self) -> bytes:
        if self._words is not None:
            return bytes(self._words) + bytes(self._flags)
        return _encode(self._bit_generator.state)

    def set(self, data: bytes) -> None:
        if self._words is not None:
            words, flags = self._words, self._flags
            words[0], words[1], words[2], words[3], flags[0] = _WORDS.unpack(data)
        else:
            self._bit_generator.state = _decode(data)
