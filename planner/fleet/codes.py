"""Values kept under int64 codes (the codes sorted), looked up and added a whole array at a time.

The fleet search keeps results by the coordinates of the points they concern: a point gets a number, a pair of
points the code of their two numbers, and a result is found again by binary search over the codes seen
(``np.searchsorted``), where a dict would cost one lookup per pair in Python.

>>> memo = CodeMemo(np.int64)
>>> memo.add(np.array([7, 3, 7]), np.array([70, 30, 71]))  # a repeated code keeps its first value
>>> hit, values = memo.find(np.array([3, 5, 7]))
>>> hit.tolist(), values[hit].tolist(), len(memo)
([True, False, True], [30, 70], 2)
"""

from __future__ import annotations

import numpy as np


class CodeMemo:
    """Sorted int64 codes, each with a value (of dtype)."""

    def __init__(self, dtype) -> None:
        self.codes = np.zeros(0, dtype=np.int64)
        self.values = np.zeros(0, dtype=dtype)

    def __len__(self) -> int:
        return len(self.codes)

    def find(self, code: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(hit, values): whether each code is kept, and its value where it is (undefined where not)."""
        seen = self.codes
        if not len(seen):
            return np.zeros(len(code), dtype=bool), np.zeros(len(code), dtype=self.values.dtype)
        at = np.minimum(np.searchsorted(seen, code), len(seen) - 1)
        return seen[at] == code, self.values[at]

    def add(self, code: np.ndarray, values: np.ndarray) -> None:
        """Keep codes not kept yet, each with its value (a code given twice: its first value)."""
        if not len(code):
            return
        codes, first = np.unique(code, return_index=True)
        where = np.searchsorted(self.codes, codes)
        self.codes = np.insert(self.codes, where, codes)
        self.values = np.insert(self.values, where, np.asarray(values)[first])
