"""ParaView output of a run over MPI ranks: each rank writes its own bodies of a frame
(`frame_NNNNN_rRRRR.vtu`, by io/vtk.py's meshio writer), rank 0 the `frame_NNNNN.pvtu` that
joins the pieces and the walls, listed in `frames.pvd` as in a one-rank run (io/vtk.py's
layout, with the .pvtu where a one-rank run has its .vtu). Point data as one-rank frames, plus
`rank` (the owner)."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..io.vtk import VTKWriter, _write_atomically, body_point_data, write_bodies

_PIECE_FILE = re.compile(r"^frame_(\d+)(_r\d+\.vtu|\.pvtu)$")
# VTK's names of the numpy types of body_point_data's arrays
_VTK_TYPES = {np.dtype(np.float64): "Float64", np.dtype(np.int64): "Int64",
              np.dtype(np.int32): "Int32"}


class PartitionedVTKWriter(VTKWriter):
    """`write_frame(time, state, wall_points)` on every rank with its own bodies (state:
    theirs, state.body_id their global ids); collective."""

    def __init__(self, directory: Path, model, comm):
        self.comm = comm
        self.root = comm.Get_rank() == 0
        super().__init__(directory, model)

    def write_frame(self, time: float, state, wall_points) -> None:
        from mpi4py import MPI

        from .collective import together

        gid = state.body_id
        index = self.comm.bcast(len(self._entries) if self.root else None, root=0)
        piece = f"frame_{index:05d}_r{self.comm.Get_rank():04d}.vtu"
        radius = self.radius[gid]
        data = body_point_data(state, radius, gid, self.species[gid], self.mass[gid])
        together(self.comm, lambda: write_bodies(
            self.directory / piece, state, radius, gid, self.species[gid], self.mass[gid],
            extra={"rank": np.full(gid.size, self.comm.Get_rank(), np.int32)}))
        # the bed's extent, which the open sides of a box are drawn to
        low = np.min(state.position - radius[:, None], axis=0, initial=np.inf) \
            if gid.size else np.full(self.dim, np.inf)
        high = np.max(state.position + radius[:, None], axis=0, initial=-np.inf) \
            if gid.size else np.full(self.dim, -np.inf)
        self.comm.Allreduce(MPI.IN_PLACE, low, op=MPI.MIN)
        self.comm.Allreduce(MPI.IN_PLACE, high, op=MPI.MAX)
        pieces = self.comm.gather(piece, root=0)

        def join():
            frame_file = f"frame_{index:05d}.pvtu"
            data["rank"] = np.zeros(0, np.int32)
            _write_atomically(self.directory / frame_file, _pvtu(pieces, data).encode())
            walls_file = self._write_walls(index, wall_points, np.array([low, high]),
                                           np.zeros(2))
            self._entries.append((float(time), frame_file, walls_file))
            self._append_pvd()

        together(self.comm, join, root_only=True)

    def truncate(self, frame_count: int) -> None:
        """VTKWriter.truncate, and the pieces and .pvtu of the dropped frames (rank 0)."""
        if not self.root:
            return
        super().truncate(frame_count)
        for path in self.directory.iterdir():
            match = _PIECE_FILE.match(path.name)
            if match and int(match.group(1)) >= frame_count:
                path.unlink()


def _pvtu(pieces, point_data: dict) -> str:
    """A PUnstructuredGrid that lists the pieces, with the arrays every piece has."""
    arrays = []
    for name, values in point_data.items():
        values = np.asarray(values)
        components = values.shape[1] if values.ndim == 2 else 1
        arrays.append(f'<PDataArray type="{_VTK_TYPES[values.dtype]}" Name="{name}" '
                      f'NumberOfComponents="{components}"/>')
    sources = "".join(f'<Piece Source="{p}"/>\n' for p in pieces)
    return ('<?xml version="1.0"?>\n'
            '<VTKFile type="PUnstructuredGrid" version="0.1" byte_order="LittleEndian">\n'
            '<PUnstructuredGrid GhostLevel="0">\n<PPointData>\n' + "\n".join(arrays) +
            '\n</PPointData>\n<PPoints>\n<PDataArray type="Float64" NumberOfComponents="3"/>\n'
            '</PPoints>\n' + sources + '</PUnstructuredGrid>\n</VTKFile>\n')
