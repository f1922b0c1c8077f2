"""Each contact's rows of A as one dense block with its columns: the layout the matrix-free
solvers (Gauss-Seidel sweeps, the dual solver's block passes) work on instead of the CSC.

`ContactBlocks.gather(qp, exact, mu)` makes one O(nnz) pass per step
(_gauss_seidel_kernels.gather_blocks): B_c (rows x width, column-major; width = the distinct
columns the contact's rows touch, at most two bodies' dofs), its column indices, and
W_c = B_c B_c^T. Buffers grow by doubling and are reused from step to step.
"""
from __future__ import annotations

import numpy as np

from . import _gauss_seidel_kernels as kernels


class ContactBlocks:
    """The per-step dense blocks and their offsets, in buffers grown by doubling."""

    def __init__(self):
        self._arrays = {}

    def array(self, name, size, dtype=np.float64):
        have = self._arrays.get(name)
        if have is None or have.shape[0] < size:
            have = np.empty(max(2 * size, 16), dtype)
            self._arrays[name] = have
        return have[:size]

    def gather(self, qp, exact, mu, gram: bool = True) -> dict:
        """The blocks of qp's contacts: block, cols, w (W_c), local (the closed-form
        constants of W_c = diag(a, b, b) blocks), block_start, col_start, w_start, width,
        diagonal (W_c = diag(a, b, b) with friction). gram=False leaves w and local unset
        (diagonal all False): a solver that never reads W_c skips its m^2 sums a contact."""
        n_contacts = qp.row_start.shape[0] - 1
        contact_of_row = self.array("contact_of_row", qp.n_rows, np.int64)
        width = self.array("width", n_contacts, np.int64)
        kernels.block_widths(qp.col_ptr, qp.row_index, qp.row_start, contact_of_row, width)
        block_start = self.array("block_start", n_contacts + 1, np.int64)
        col_start = self.array("col_start", n_contacts + 1, np.int64)
        w_start = self.array("w_start", n_contacts + 1, np.int64)
        kernels.block_offsets(qp.row_start, width, block_start, col_start, w_start)
        block = self.array("block", int(block_start[-1]))
        cols = self.array("cols", int(col_start[-1]), np.int64)
        w = self.array("w", int(w_start[-1]))
        slot = self.array("slot", n_contacts, np.int64)
        diagonal = self.array("diagonal", n_contacts, np.bool_)
        local = self.array("local", 8 * n_contacts).reshape(n_contacts, 8)
        kernels.gather_blocks(qp.col_ptr, qp.row_index, qp.values, qp.row_start,
                              contact_of_row, width, block_start, col_start, w_start,
                              slot, block, cols, w, diagonal, local, exact, mu,
                              gram)
        return dict(block=block, cols=cols, w=w, local=local, block_start=block_start,
                    col_start=col_start, w_start=w_start, width=width, diagonal=diagonal)
