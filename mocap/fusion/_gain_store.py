"""The RTS gains of a long forward pass kept in a temporary file, not in memory.

The gains ``C_k`` (float32, 15 × 15, 900 B per epoch: 200 MB an hour at 60 Hz) are the largest
part of the filter's history and the smoother reads each once, backwards. They are also the
smallest form of what the backward pass needs: recomputing ``C_k = P⁺_k Φ_kᵀ (P⁻_{k+1})⁻¹`` there
would need ``P⁺_k`` and ``P⁻_{k+1}`` (120 floats each, symmetric) plus ``Φ_k`` and a second
propagation. So a long pass writes them to a temporary file instead: the compiled epoch loop
fills an anonymous memory map (the same C-contiguous float32 array to the kernel), and after
each chunk of intervals the chunk is appended to the file and its pages are returned to the OS
(``madvise(MADV_DONTNEED)``); only the chunk being filled stays resident. The smoother reads the
file back in blocks, last block first (:func:`mocap.fusion.rts_corrections`), with the same
values bit for bit. The file goes to :func:`tempfile.gettempdir` (``TMPDIR``); where that is a
tmpfs (RAM-backed ``/tmp``), the gains leave the process's memory but not the machine's: point
``TMPDIR`` at a disk then.
"""
from __future__ import annotations

import mmap
import tempfile

import numpy as np

PAGE = mmap.PAGESIZE


class GainStore:
    """RTS gains ``(C, n, n)`` float32, written by the forward pass and spilled to a file.

    Parameters
    ----------
    n_gains, n : int
        Number of gains ``C`` and the error-state size ``n``.

    Attributes
    ----------
    array : ndarray (C, n, n) float32
        Where the filter writes gain ``j`` (an anonymous memory map; the rows before
        ``spilled`` read as zeros once spilled).
    spilled : int
        Gains ``0 … spilled-1`` are in the file.
    """

    def __init__(self, n_gains: int, n: int):
        self.shape = (max(int(n_gains), 0), n, n)
        self.dtype = np.dtype(np.float32)
        self._row = n * n * self.dtype.itemsize
        self._map = mmap.mmap(-1, max(self.shape[0] * self._row, 1), flags=mmap.MAP_PRIVATE)   # private: released pages read as 0
        self.array = np.frombuffer(self._map, self.dtype, count=self.shape[0] * n * n).reshape(self.shape)
        self._file = tempfile.TemporaryFile(prefix="strokelab-rts-gains-")
        self.spilled = 0

    def __len__(self) -> int:
        return self.shape[0]

    def spill(self, upto: int) -> None:
        """Append gains ``spilled … upto-1`` to the file and release the memory pages they alone fill."""
        upto = min(int(upto), len(self))
        if upto <= self.spilled:
            return
        a, b = self.spilled * self._row, upto * self._row
        self._file.write(memoryview(self._map)[a:b])
        lo, hi = -(-a // PAGE) * PAGE, (b // PAGE) * PAGE       # whole pages inside [a, b) only
        if hi > lo:
            self._map.madvise(mmap.MADV_DONTNEED, lo, hi - lo)
        self.spilled = upto

    def blocks_reversed(self, block: int = 8192):
        """Yield ``(k0, k1, gains[k0:k1])`` for consecutive blocks, the last block first (spilled
        gains read back from the file, the rest from memory)."""
        k1 = len(self)
        while k1 > 0:
            k0 = max(k1 - block, 0)
            if k1 <= self.spilled:
                buf = bytearray((k1 - k0) * self._row)
                self._file.seek(k0 * self._row)
                if self._file.readinto(buf) != len(buf):
                    raise OSError("the RTS gains' temporary file is shorter than written")
                yield k0, k1, np.frombuffer(buf, self.dtype).reshape((k1 - k0,) + self.shape[1:])
            else:
                k0 = max(k0, self.spilled)
                yield k0, k1, self.array[k0:k1]
            k1 = k0

    def close(self) -> None:
        """Delete the file and unmap the memory (the store is empty afterwards)."""
        self.array = np.zeros((0,) + self.shape[1:], self.dtype)
        self.shape = self.array.shape
        self.spilled = 0
        self._file.close()
        try:
            self._map.close()
        except BufferError:             # a view of the map is still alive somewhere: freed with it
            pass
