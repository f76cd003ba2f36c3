"""A single-writer ring of sample rows that readers copy without locking.

The writer stores rows and only then publishes the new count; a reader copies a window
and checks, with the count read afterwards, that none of it was overwritten meanwhile
(the buffer is kept much larger than any window read). The rows and the count live in
one float64 buffer, which may be shared memory: the live session's process writes, the
dashboard's process reads (:mod:`rehab_app.engine.process`).
"""

from __future__ import annotations

import numpy as np


class SampleRing:
    """Ring of ``capacity`` rows of ``width`` floats over ``buffer`` (allocated if None).

    ``buffer`` must hold :meth:`size_for` floats: the count, then the rows.
    """

    def __init__(self, capacity: int, width: int, buffer: np.ndarray | None = None) -> None:
        size = self.size_for(capacity, width)
        if buffer is None:
            buffer = np.zeros(size)
        if buffer.shape != (size,) or buffer.dtype != np.float64:
            raise ValueError(f"the ring needs a float64 buffer of {size} values")
        self._header = buffer[:1]
        self._rows = buffer[1:].reshape(capacity, width)
        self.capacity = capacity
        self.width = width

    @staticmethod
    def size_for(capacity: int, width: int) -> int:
        return 1 + capacity * width

    @property
    def count(self) -> int:
        """Rows ever appended (grows forever; use it to see whether anything is new)."""
        return int(self._header[0])

    def __len__(self) -> int:
        return min(self.count, self.capacity)

    def extend(self, rows: np.ndarray) -> None:
        """Append ``rows`` (shape ``(k, width)``, ``k`` below half the capacity)."""
        count = self.count
        index = (count + np.arange(len(rows))) % self.capacity
        self._rows[index] = rows
        self._header[0] = count + len(rows)

    def latest(self, n: int | None = None) -> np.ndarray:
        """Copy of the last ``n`` rows (at most half the capacity), oldest first."""
        window = self.capacity // 2 if n is None else min(n, self.capacity // 2)
        while True:
            end = self.count
            start = max(0, end - window)
            rows = self._rows[np.arange(start, end) % self.capacity]
            if self.count - start <= self.capacity:
                return rows
