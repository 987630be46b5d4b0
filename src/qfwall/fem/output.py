"""ParaView output (XDMF time series) and restart checkpoints.

``fields.xdmf`` (+ ``.h5``) holds, at every written step (time = step number), the
displacement ``u`` (P1; P2 solutions are interpolated) and DG0 cell fields (volume averages
over the cell's quadrature points): ``D``, ``theta``, ``eps_f`` (tensor), ``eps_f_max``
(its largest principal value), ``eps``, ``sig`` (tensors), ``crack_opening``
(``h * eps_f_max``, continuum spec §3) and the static fields ``h``, ``eps0``, ``B0``,
``material``. Couplings write their functions to ``<name>.xdmf`` (one file per mesh).
"""

from __future__ import annotations

from pathlib import Path

import dolfinx
import numpy as np
from dolfinx.io import XDMFFile
from mpi4py import MPI

from qfwall.material import layout as L
from qfwall.material.kernel import theta_of_state

_T = np.array([[0, 5, 4], [5, 1, 3], [4, 3, 2]])  # Mandel index of tensor entry (i, j)
_S = np.where(np.arange(9).reshape(3, 3) // 3 == np.arange(9).reshape(3, 3) % 3, 1.0,
              1.0 / np.sqrt(2.0))


def mandel_to_tensor(m: np.ndarray) -> np.ndarray:
    """(n, 6) Mandel -> (n, 3, 3) tensors."""
    return m[:, _T] * _S


class FieldWriter:
    """Writes the displacement and the cell fields of a :class:`~qfwall.fem.problem.Problem`."""

    def __init__(self, path: Path, problem, couplings=()):
        self.p = problem
        msh = problem.mesh
        self.comm = msh.comm
        gdim = msh.geometry.dim
        self.file = XDMFFile(self.comm, str(path), "w")
        self.file.write_mesh(msh)
        self.V1 = dolfinx.fem.functionspace(msh, ("Lagrange", 1, (gdim,)))
        self.u1 = dolfinx.fem.Function(self.V1, name="u")
        S0 = dolfinx.fem.functionspace(msh, ("DG", 0))
        T0 = dolfinx.fem.functionspace(msh, ("DG", 0, (3, 3)))
        self.scalars = {k: dolfinx.fem.Function(S0, name=k) for k in
                        ("D", "theta", "eps_f_max", "crack_opening", "h", "eps0", "B0",
                         "material")}
        self.tensors = {k: dolfinx.fem.Function(T0, name=k) for k in ("eps_f", "eps", "sig")}
        tdim = msh.topology.dim
        self.n_owned = msh.topology.index_map(tdim).size_local
        self.dof0 = S0.dofmap.list[: self.n_owned, 0]
        self.coupling_files = []
        # a restart writes fields_from_step<N>.xdmf: its couplings get the same suffix
        # (rebar_from_step<N>.xdmf), so the series written before the restart are kept
        suffix = path.stem[len("fields"):] if path.stem.startswith("fields") else ""
        for c in couplings:
            funcs = c.output_fields()
            if funcs:
                by_mesh: dict[int, list] = {}
                for f in funcs.values():
                    by_mesh.setdefault(id(f.function_space.mesh), []).append(f)
                for j, fs in enumerate(by_mesh.values()):
                    name = c.name if j == 0 else f"{c.name}_{j}"
                    fx = XDMFFile(self.comm, str(path.parent / f"{name}{suffix}.xdmf"), "w")
                    fx.write_mesh(fs[0].function_space.mesh)
                    self.coupling_files.append((fx, fs))

    def _set(self, f: dolfinx.fem.Function, values: np.ndarray) -> None:
        bs = f.function_space.dofmap.index_map_bs
        f.x.array.reshape(-1, bs)[self.dof0] = values[: self.n_owned].reshape(self.n_owned, bs)
        f.x.scatter_forward()

    def write(self, t: float) -> None:
        p = self.p
        q = p.state
        st = q.state
        self.u1.interpolate(p.u)
        theta = np.zeros(q.n)
        theta_of_state(st, q.props, theta)
        avg = q.cell_average
        ef = mandel_to_tensor(avg(st[:, L.EPS_F]))
        ef_max = np.linalg.eigvalsh(ef)[:, -1]
        h = p.cell_fields["h"]
        values = {"D": avg(st[:, L.D]), "theta": avg(theta), "eps_f_max": ef_max,
                  "crack_opening": h * ef_max}
        for k in ("h", "eps0", "B0", "material"):
            values[k] = p.cell_fields[k]
        for k, v in values.items():
            self._set(self.scalars[k], np.asarray(v).reshape(-1))
        self._set(self.tensors["eps_f"], ef.reshape(-1, 9))
        self._set(self.tensors["eps"], mandel_to_tensor(avg(st[:, L.EPS])).reshape(-1, 9))
        self._set(self.tensors["sig"], mandel_to_tensor(avg(st[:, L.SIG])).reshape(-1, 9))
        self.file.write_function(self.u1, t)
        for f in (*self.scalars.values(), *self.tensors.values()):
            self.file.write_function(f, t)
        for fx, fs in self.coupling_files:
            for f in fs:
                fx.write_function(f, t)

    def close(self) -> None:
        self.file.close()
        for fx, _ in self.coupling_files:
            fx.close()


#: grid of the coordinate keys of a checkpoint (m): dof coordinates rounded to 1 nm
KEY_GRID = 1e-9


def coordinate_keys(x: np.ndarray) -> np.ndarray:
    """Partition-independent keys (n, 3) int64 of points ``x`` (n, 3): the coordinates on a
    1 nm grid (the same mesh gives the same coordinates bit for bit on any partition)."""
    return np.round(np.asarray(x, dtype=np.float64)[:, :3] / KEY_GRID).astype(np.int64)


def key_map(saved: np.ndarray, local: np.ndarray, what: str) -> np.ndarray:
    """Index into ``saved`` of every row of ``local`` (keys (n, k) int64, rows of ``saved``
    may repeat: ghosts); a clear error when one is missing (another mesh)."""
    ns = saved.shape[0]
    _, inv = np.unique(np.concatenate([saved, local]), axis=0, return_inverse=True)
    inv = inv.ravel()
    at = np.full(inv.max() + 1 if inv.size else 0, -1, dtype=np.int64)
    at[inv[:ns]] = np.arange(ns)
    idx = at[inv[ns:]]
    if np.any(idx < 0):
        raise ValueError(f"restart: {int(np.sum(idx < 0))} {what} of this run are not in the "
                         "checkpoint (another mesh or mesh size?)")
    return idx


def _point_keys(problem) -> np.ndarray:
    """Keys (points, 2) of the quadrature points: original cell index, point number."""
    q = problem.state
    cells = problem.mesh.topology.original_cell_index[: q.num_cells].astype(np.int64)
    return np.stack([np.repeat(cells, q.nq), np.tile(np.arange(q.nq), q.num_cells)], axis=1)


def save_checkpoint(path: Path, problem, couplings, meta: dict,
                    prev: list[np.ndarray] | None = None) -> None:
    """Per-rank ``checkpoint_r<rank>.npz``: fields, committed state, driver ``meta``, and the
    keys (dof coordinates, original cell indices) that restore them on another partition;
    ``prev``: the fields of the committed state before (the secant predictor's and the arc
    length's last increment), restored by :func:`load_checkpoint` as ``meta["prev_fields"]``."""
    s = problem.system
    data = {f"field{k}": f.x.array.copy() for k, f in enumerate(s.fields)}
    for k, a in enumerate(prev or []):
        data[f"prev{k}"] = a
    for k, f in enumerate(s.fields):
        data[f"key{k}"] = coordinate_keys(f.function_space.tabulate_dof_coordinates())
    data["state"] = problem.state.state
    data["state_key"] = _point_keys(problem)
    data["f_ref_norm"] = np.array([s.norm(s.f_ref.array_r)])
    for c in couplings:
        for k, v in c.checkpoint().items():
            data[f"c_{c.name}_{k}"] = v
    data["meta_keys"] = np.array(list(meta.keys()))
    data["meta_values"] = np.array([float(v) for v in meta.values()])
    data["nranks"] = np.array([problem.mesh.comm.size])
    tmp = path.parent / (path.name + ".tmp.npz")
    np.savez(tmp, **data)
    tmp.replace(path)


def _same_layout(data, problem) -> bool:
    s = problem.system
    if int(data["nranks"][0]) != problem.mesh.comm.size or "state_key" not in data.files:
        return False
    for k, f in enumerate(s.fields):
        key = coordinate_keys(f.function_space.tabulate_dof_coordinates())
        if data[f"key{k}"].shape != key.shape or not np.array_equal(data[f"key{k}"], key):
            return False
    return np.array_equal(data["state_key"], _point_keys(problem))


def load_checkpoint(path: Path, problem, couplings) -> dict:
    """Restore the state written by :func:`save_checkpoint`. When this run's partition is
    the checkpoint's, from this rank's file; otherwise (another number of ranks, or a mesh
    whose shared vertices were given to other ranks: dolfinx 0.9 does not fix their owner,
    seen on the wall), from the files of all ranks, by dof coordinates and original cell
    indices (couplings: :meth:`Coupling.restore_from_ranks`)."""
    first = path.parent / "checkpoint_r0.npz"
    if not first.is_file():
        raise FileNotFoundError(f"restart: checkpoint {str(first)!r} not found")
    comm = problem.mesh.comm
    data = np.load(path) if path.is_file() else None  # (more ranks than the checkpoint's)
    same = comm.allreduce(bool(data is not None and _same_layout(data, problem)), op=MPI.LAND)
    s = problem.system
    prev = None
    if same:
        for k, f in enumerate(s.fields):
            f.x.array[:] = data[f"field{k}"]
        if "prev0" in data.files:
            prev = [data[f"prev{k}"].copy() for k in range(len(s.fields))]
        problem.state.state[:] = data["state"]
        problem.state.trial[:] = data["state"]
        for c in couplings:
            prefix = f"c_{c.name}_"
            c.restore({k[len(prefix):]: data[k] for k in data.files if k.startswith(prefix)})
    else:
        data, prev = _remap(path, problem, couplings)
    meta = dict(zip([str(k) for k in data["meta_keys"]], data["meta_values"].tolist(),
                    strict=True))
    if prev is not None:
        meta["prev_fields"] = prev
    return meta


def _remap(path: Path, problem, couplings):
    """Restore from the checkpoint files of every rank of the run that wrote them."""
    first = np.load(path.parent / "checkpoint_r0.npz")
    n = int(first["nranks"][0])
    if "state_key" not in first.files:
        raise ValueError(f"restart: {str(path.parent)!r} holds a checkpoint written on {n} "
                         f"rank(s) without keys (before session 10); restart on {n} rank(s) "
                         "with the same partition")
    files = [np.load(path.parent / f"checkpoint_r{r}.npz") for r in range(n)]
    s = problem.system
    has_prev = all("prev0" in d.files for d in files)
    prev = [] if has_prev else None
    for k, f in enumerate(s.fields):
        bs = f.function_space.dofmap.index_map_bs
        keys = np.concatenate([d[f"key{k}"] for d in files])
        vals = np.concatenate([d[f"field{k}"].reshape(-1, bs) for d in files])
        idx = key_map(keys, coordinate_keys(f.function_space.tabulate_dof_coordinates()),
                      f"dofs of field {k}")
        f.x.array[:] = vals[idx].ravel()
        if has_prev:
            pv = np.concatenate([d[f"prev{k}"].reshape(-1, bs) for d in files])
            prev.append(pv[idx].ravel())
    keys = np.concatenate([d["state_key"] for d in files])
    vals = np.concatenate([d["state"] for d in files])
    st = vals[key_map(keys, _point_keys(problem), "quadrature points")]
    problem.state.state[:] = st
    problem.state.trial[:] = st
    for c in couplings:
        prefix = f"c_{c.name}_"
        c.restore_from_ranks([{k[len(prefix):]: d[k] for k in d.files if k.startswith(prefix)}
                              for d in files])
    return first, prev
