"""The track–bridge model: assembled M, C, K, supports, loads, monitors and modes.

One object that both the FMU slave and the monolithic solver use. Units SI; z downward.

Call order: ``model = TrackBridgeModel.from_params(scenario_sections)``; then
``model.integrator(dt, gamma, beta)`` for a time integrator on the free DOFs,
``model.load_vector(x, Fz)`` for moving forces, ``model.channels(...)`` for monitors,
``model.static(f)`` and ``model.modes(n)`` for static and modal analysis.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .assembly import Triplets
from .bridge import Bridge
from .elements.beam import RX, UX, UY, UZ
from .newmark import Newmark, factorize
from .track import SIDES, SlabTrack


@dataclass(frozen=True)
class Channel:
    """A monitored quantity: ``value = Σ val·q[idx]`` of the displacement (``kind = "u"``),
    velocity (``"v"``) or acceleration (``"a"``) vector ``q`` (full DOF numbering)."""

    name: str
    unit: str
    kind: str
    idx: np.ndarray
    val: np.ndarray
    description: str = ""


def rayleigh_coefficients(zeta: float, f1: float, f2: float) -> tuple[float, float]:
    """(α, β) of C = αM + βK with damping ratio ζ at f1 and f2 (Hz)."""
    w1, w2 = 2 * np.pi * f1, 2 * np.pi * f2
    return 2 * zeta * w1 * w2 / (w1 + w2), 2 * zeta / (w1 + w2)


def simply_supported_frequency(n: int, L: float, EI: float, m: float) -> float:
    """n-th bending frequency (Hz) of a simply supported Euler–Bernoulli beam."""
    return (n * np.pi / L) ** 2 * np.sqrt(EI / m) / (2 * np.pi)


def format_x(x: float) -> str:
    """x in channel names: ``150.0``, ``12.345``."""
    return repr(round(float(x), 6))


class TrackBridgeModel:
    """Assembled track–bridge system: the bridge and, with ``track.type = "slab"``, the slab
    track on it (rails, pads, slabs, slab–girder layer, approach and exit on subgrade)."""

    def __init__(self, bridge: Bridge, track: SlabTrack | None, M: sp.csr_matrix,
                 C: sp.csr_matrix, K: sp.csr_matrix, K_subgrade: sp.csr_matrix,
                 fixed: np.ndarray) -> None:
        self.bridge, self.track = bridge, track
        self.M, self.C, self.K = M, C, K
        self.K_subgrade = K_subgrade
        self.n_dofs = M.shape[0]
        self.fixed = np.unique(fixed)
        mask = np.ones(self.n_dofs, dtype=bool)
        mask[self.fixed] = False
        self.free = np.flatnonzero(mask)
        self.rayleigh = (0.0, 0.0)
        self._contact_elements: tuple | None = None

    @classmethod
    def from_params(cls, sc: dict) -> TrackBridgeModel:
        """Build from validated scenario sections ([bridge], [piers], [track])."""
        b = dict(sc["bridge"])
        t = sc["track"]
        slab_track = t["type"] == "slab"
        if b["x_start"] is None:
            b["x_start"] = t["approach_length"] if slab_track else 0.0
        bridge = Bridge.from_params(b, sc.get("piers"), dof0=0)
        track = SlabTrack.from_params(t, bridge, dof0=bridge.n_dofs) if slab_track else None
        n = bridge.n_dofs + (track.n_dofs if track else 0)
        Tg = Triplets(n)
        bridge.assemble_girders(Tg)
        Kg, Mg = Tg.to_csr("K"), Tg.to_csr("M")
        Ts = Triplets(n)
        bridge.assemble_supports(Ts)
        Tt = Triplets(n)
        if track is not None:
            track.assemble(Tt, bridge)
        K = Kg + Ts.to_csr("K") + Tt.to_csr("K")
        M = Mg + Ts.to_csr("M") + Tt.to_csr("M")
        C = Ts.to_csr("C") + Tt.to_csr("C")
        zeta = b["damping_ratio"]
        alpha = beta = 0.0
        if zeta > 0:
            f = b["rayleigh_frequencies"]
            if f is None:
                s = bridge.girders[0].section
                f = [simply_supported_frequency(k, b["span_length"], s.E * s.Iy,
                                                s.mass_per_length) for k in (1, 3)]
            alpha, beta = rayleigh_coefficients(zeta, f[0], f[1])
            C = C + alpha * Mg + beta * Kg
        # The subgrade's own stiffness, for its share of the support reactions.
        Tsub = Triplets(n)
        if track is not None:
            track.assemble_subgrade(Tsub, bridge, damping=False)
        model = cls(bridge, track, M, sp.csr_matrix(C), K, Tsub.to_csr("K"),
                    bridge.fixed_dofs())
        model.rayleigh = (alpha, beta)
        return model

    # -- extent -----------------------------------------------------------------------
    @property
    def x_begin(self) -> float:
        """Start of the loaded structure (m): the track's start, or the first girder's."""
        return 0.0 if self.track else self.bridge.x_begin

    @property
    def x_end(self) -> float:
        return self.track.x_end if self.track else self.bridge.x_end

    def dof_counts(self) -> dict[str, int]:
        """DOFs per component."""
        out = {"girder": int(self.bridge.girder_dofs().size),
               "pier": int(self.bridge.pier_dofs.size)}
        if self.track:
            out.update(self.track.dof_counts())
        return out

    def dof_x(self) -> np.ndarray:
        """x (m) of the node of every DOF (girders, rails, slab); NaN for DOFs without a
        position along the track (pier tops), which a truncation window always keeps."""
        x = np.full(self.n_dofs, np.nan)
        lines = list(self.bridge.girders) + (list(self.track.rails) if self.track else [])
        for g in lines:
            x[g.dof0:g.dof0 + g.n_dofs] = np.repeat(g.x_nodes, 6)
        if self.track is not None:
            slab = self.track.slab
            for name in ("w", "rx", "ry", "v", "rz"):
                try:
                    xs, _, dofs = slab.node_dofs(name)
                except ValueError:
                    continue
                x[dofs] = xs
        return x

    # -- contacts -----------------------------------------------------------------------
    #: lateral offset (m) of the contact line of each side from the track centre line
    #: when there is no track (the wheels run on the girder's deck on the rail lines)
    NO_TRACK_RAIL_Y = (-0.75, 0.75)

    def contact_interp(self, side: int, x: np.ndarray, component: str, deriv: int = 0
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Interpolation ``(idx, val, inside)`` (n, 6) of the running line of ``side``
        (0 left, 1 right) at x: the rail centroid on a slab track, else the girder's deck
        point under the rail line (rigidly linked, so roll adds rx·dy to uz)."""
        x = np.atleast_1d(np.asarray(x, dtype=float))
        if self.track is not None:
            return self.track.rails[side].interp(x, component, deriv=deriv)
        g = self.bridge.girders[0]
        return self.bridge.interp(x, component, dy=self.NO_TRACK_RAIL_Y[side] - g.y,
                                  deriv=deriv)

    def contact_elements(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                        np.ndarray]:
        """The beam elements the running lines of both sides lie on: ``(x1, x2, base, off,
        dy)`` — start and end x (m) and first global DOF (12 DOFs follow) of every element,
        side s using elements ``off[s] … off[s+1] − 1`` (sorted by x), and the lateral
        offset ``dy[s]`` (m) of the running line from the beam axis (the rail centroid on a
        slab track; without a track the girder's deck under the rail line, rigidly linked,
        so roll adds rx·dy to uz). Cached; the input of ``kernels.contact_tables``."""
        if self._contact_elements is None:
            if self.track is not None:
                rails = self.track.rails
                x1 = [r.x_nodes[:-1] for r in rails]
                x2 = [r.x_nodes[1:] for r in rails]
                base = [r.element_dofs()[:, 0] for r in rails]
                dy = np.zeros(2)
            else:
                t = self.bridge._element_table()
                x1, x2, base = [t[0]] * 2, [t[1]] * 2, [t[2]] * 2
                y0 = self.bridge.girders[0].y
                dy = np.array([self.NO_TRACK_RAIL_Y[0] - y0, self.NO_TRACK_RAIL_Y[1] - y0])
            off = np.array([0, x1[0].size, x1[0].size + x1[1].size], dtype=np.int64)
            self._contact_elements = (np.concatenate(x1), np.concatenate(x2),
                                      np.concatenate(base).astype(np.int64), off, dy)
        return self._contact_elements

    def contact_dofs(self) -> np.ndarray:
        """Every DOF a contact interpolation can touch (the rails, or the girders)."""
        if self.track is not None:
            return np.concatenate([np.arange(r.dof0, r.dof0 + r.n_dofs)
                                   for r in self.track.rails])
        return self.bridge.girder_dofs()

    # -- loads ------------------------------------------------------------------------
    def vertical_load_interp(self, x: np.ndarray, side: int | None = None
                             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Where a vertical moving force acts: ``(idx, val, inside)`` at global x (n,).

        Without a track: the girder under the track centre line (y = 0). With a slab track:
        the rail ``side`` (0 left, 1 right) centroid; ``side=None`` splits the force equally
        between both rails (weights of both rails side by side, shape (n, 12)).
        """
        x = np.atleast_1d(np.asarray(x, dtype=float))
        if self.track is None:
            g = self.bridge.girders[0]
            return self.bridge.interp(x, "uz", dy=0.0 - g.y)
        if side is not None:
            return self.track.rail_interp(side, x)
        il, vl, inl = self.track.rail_interp(0, x)
        ir, vr, _ = self.track.rail_interp(1, x)
        return np.hstack([il, ir]), 0.5 * np.hstack([vl, vr]), inl

    def load_vector(self, x: np.ndarray, Fz: np.ndarray) -> np.ndarray:
        """Consistent nodal load vector (full DOFs) of vertical point forces Fz (N, + down)
        at positions x (m), shared by the two rails on a slab track; forces off the
        structure (or over a gap between girders without track) are dropped."""
        idx, val, inside = self.vertical_load_interp(x)
        w = val[inside] * np.asarray(Fz, dtype=float)[inside, None]
        return np.bincount(idx[inside].ravel(), w.ravel(), minlength=self.n_dofs)

    # -- monitors ---------------------------------------------------------------------
    @staticmethod
    def _uz_az(name: str, idx: np.ndarray, val: np.ndarray) -> list[Channel]:
        return [Channel(f"{name}.uz", "m", "u", idx, val, "vertical displacement (+ down)"),
                Channel(f"{name}.az", "m/s^2", "a", idx, val, "vertical acceleration (+ down)")]

    def girder_channels(self, x: np.ndarray, names: list[str]) -> list[Channel]:
        """Vertical displacement and acceleration of the girder centroid at each x."""
        x = np.asarray(x, dtype=float)
        idx, val, inside = self.bridge.interp(x, "uz")
        out = []
        for i, name in enumerate(names):
            if not inside[i]:
                raise ValueError(f"monitor {name} at x = {x[i]:g} m is not on a girder")
            out += self._uz_az(name, idx[i], val[i])
        return out

    def rail_channels(self, x: np.ndarray) -> list[Channel]:
        """``rail.<side>.x=<x>.uz/.az`` of both rails at each x."""
        if self.track is None:
            raise ValueError("rail monitors need track.type = 'slab'")
        out = []
        for side, label in enumerate(SIDES):
            idx, val, inside = self.track.rail_interp(side, x)
            for i, xi in enumerate(x):
                if not inside[i]:
                    raise ValueError(f"rail monitor at x = {xi:g} m is off the track "
                                     f"(0 .. {self.x_end:g} m)")
                out += self._uz_az(f"rail.{label}.x={format_x(xi)}", idx[i], val[i])
        return out

    def slab_channels(self, x: np.ndarray, names: list[str]) -> list[Channel]:
        """Slab vertical motion on the track centre line at each x."""
        if self.track is None:
            raise ValueError("slab monitors need track.type = 'slab'")
        out = []
        for xi, name in zip(x, names):
            idx, val = self.track.slab.monitor(float(xi), 0.0, "uz")
            out += self._uz_az(name, idx, val)
        return out

    def girder_moment_channels(self, x: np.ndarray, names: list[str]) -> list[Channel]:
        """Vertical bending moment of the girder at each x, ``M = −EI·w''`` (N·m, + sagging:
        w = uz is + down, so a sagging girder has w'' < 0): the mean of the curvatures of the
        elements either side of x (the finite-element curvature jumps at a node)."""
        x = np.asarray(x, dtype=float)
        out = []
        for xi, name in zip(x, names):
            girder = next((g for g in self.bridge.girders
                           if g.x_nodes[0] <= xi <= g.x_nodes[-1]), None)
            if girder is None:
                raise ValueError(f"moment monitor {name} at x = {xi:g} m is not on a girder")
            EI = girder.section.E * girder.section.Iy
            h = 1e-9 * max(1.0, float(np.min(girder.lengths)))
            sides = [self.bridge.interp(np.array([xi + d]), "uz", deriv=2) for d in (-h, h)]
            idx = np.concatenate([s[0][0] for s in sides])
            val = np.concatenate([-0.5 * EI * s[1][0] for s in sides])
            out.append(Channel(f"{name}.M", "N·m", "u", idx, val,
                               "vertical bending moment (+ sagging)"))
        return out

    def default_channels(self, output: dict | None = None) -> list[Channel]:
        """Monitors: girder (and, with a track, slab on the centre line) at every span's
        mid-span, plus the points of ``output.girder_x``, ``rail_x`` and ``slab_x``."""
        output = output or {}
        mids = self.bridge.span_midpoints()
        gx = list(output.get("girder_x") or [])
        chans = self.girder_channels(
            np.array(list(mids) + gx),
            [f"bridge.span{i + 1}.mid" for i in range(mids.size)]
            + [f"bridge.x={format_x(x)}" for x in gx])
        if output.get("girder_moment"):
            chans += self.girder_moment_channels(
                mids, [f"bridge.span{i + 1}.mid" for i in range(mids.size)])
        if self.track is None:
            for key in ("rail_x", "slab_x"):
                if output.get(key):
                    raise ValueError(f"output.{key} needs track.type = 'slab'")
            return chans
        sx = list(output.get("slab_x") or [])
        chans += self.slab_channels(
            np.array(list(mids) + sx),
            [f"slab.span{i + 1}.mid" for i in range(mids.size)]
            + [f"slab.x={format_x(x)}" for x in sx])
        if output.get("rail_x"):
            chans += self.rail_channels(np.asarray(output["rail_x"], dtype=float))
        return chans

    @staticmethod
    def channel_matrix(channels: list[Channel], n: int, columns: np.ndarray) -> sp.csr_matrix:
        """Sparse (n_channels × len(columns)) matrix W with W @ q[columns] = channel values."""
        rows = np.concatenate([np.full(c.idx.size, i) for i, c in enumerate(channels)])
        cols = np.concatenate([c.idx for c in channels])
        vals = np.concatenate([c.val for c in channels])
        W = sp.coo_matrix((vals, (rows, cols)), shape=(len(channels), n)).tocsr()
        return W[:, columns]

    # -- analyses ---------------------------------------------------------------------
    def integrator(self, dt: float, gamma: float = 0.5, beta: float = 0.25) -> Newmark:
        """Newmark-β integrator on the free DOFs (factored once)."""
        f = self.free
        return Newmark(self.M[f][:, f], self.C[f][:, f], self.K[f][:, f], dt, gamma, beta)

    def static(self, f: np.ndarray) -> np.ndarray:
        """Static displacement (full DOFs, fixed ones zero) under the load vector f."""
        fr = self.free
        u = np.zeros(self.n_dofs)
        u[fr] = factorize(self.K[fr][:, fr]).solve(f[fr])
        return u

    def vertical_reactions(self, u: np.ndarray, f: np.ndarray) -> dict[str, Any]:
        """Static vertical reactions (N, upward on the structure) of a solution of K u = f:
        ``supports`` per bridge support (pier foundations or pinned bearings) and
        ``subgrade``, the total force of the subgrade springs under the approach and exit
        track (zero without a track)."""
        supports = self.bridge.vertical_reactions(u, self.K, f)
        sub = 0.0
        if self.track is not None:
            r = self.track.vertical_rigid_mode(self.n_dofs)
            sub = float(r @ (self.K_subgrade @ u))
        return {"supports": supports, "subgrade": sub}

    def modes(self, n: int = 10) -> tuple[np.ndarray, np.ndarray, list[str]]:
        """First n natural frequencies (Hz), mode shapes (full DOFs, M-normalised) and a
        label per mode from its dominant kinetic-energy share (vertical, lateral, torsion,
        axial, pier)."""
        fr = self.free
        Kf, Mf = self.K[fr][:, fr].tocsc(), self.M[fr][:, fr].tocsc()
        k = min(n, Kf.shape[0] - 2)
        w2, phi = spla.eigsh(Kf, k=k, M=Mf, sigma=-1.0, which="LM")
        order = np.argsort(w2)
        w2, phi = w2[order], phi[:, order]
        shapes = np.zeros((self.n_dofs, k))
        shapes[fr] = phi
        freqs = np.sqrt(np.maximum(w2, 0.0)) / (2 * np.pi)
        labels = [self._mode_label(shapes[:, i]) for i in range(k)]
        return freqs, shapes, labels

    def _mode_label(self, phi: np.ndarray) -> str:
        energy = phi * (self.M @ phi)
        kinds = {"axial": UX, "lateral": UY, "vertical": UZ, "torsion": RX}
        share = {}
        girder = self.bridge.girder_dofs()
        comp = (girder - self.bridge.dof0) % 6
        for name, c in kinds.items():
            share[name] = energy[girder[comp == c]].sum()
        share["pier"] = energy[self.bridge.pier_dofs.ravel()].sum()
        if self.track is not None:
            n_rail = sum(r.n_dofs for r in self.track.rails)
            share["rail"] = energy[self.track.dof0:self.track.dof0 + n_rail].sum()
            share["slab"] = energy[self.track.slab.dof0:self.track.slab.dof0
                                   + self.track.slab.n_dofs].sum()
        total = sum(share.values()) or 1.0
        best = max(share, key=lambda k: share[k])
        return f"{best} ({100 * share[best] / total:.0f} %)"
