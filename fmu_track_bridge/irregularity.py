"""Track irregularities of both rails: random profiles from standard PSDs, or measured arrays.

Channels and signs (global axes: x along the track, y to the right, z downward):

* vertical profile ``z_v = (z_left + z_right)/2`` (m, + down: a dip of the running surface),
* cross level ``Δz = z_right − z_left`` (m; + when the right rail is lower, i.e. a track
  roll ``θ = Δz/(2b)`` about +x with b = 0.75 m the half distance between the rails'
  contact points),
* alignment ``y_a = (y_left + y_right)/2`` (m, + to the right),
* gauge ``g = y_right − y_left`` (m, + when the gauge is wider than nominal).

Hence ``z_left = z_v − Δz/2``, ``z_right = z_v + Δz/2``, ``y_left = y_a − g/2``,
``y_right = y_a + g/2``.

Spectra (one-sided PSDs S(Ω) in m²/(rad/m) of the spatial angular frequency Ω = 2π/λ
(rad/m), so that ``variance = ∫ S(Ω) dΩ``; in cyclic frequency S(f) = 2π·S(Ω)):

* ``german_low`` / ``german_high``: the German high-speed spectra of low/high disturbance
  (ERRI B176 / DB; parameters as used by open German-spectrum codes, e.g. TTB-2D of
  D. Cantero, NTNU: A_v = 4.032e-7 / 1.080e-6, A_a = 2.119e-7 / 6.125e-7,
  A_g = 5.32e-8 / 1.032e-7 m·rad, Ω_c = 0.8246, Ω_r = 0.0206, Ω_s = 0.438 rad/m, b = 0.75 m)::

      S_v = A_v Ω_c² / ((Ω² + Ω_r²)(Ω² + Ω_c²))            vertical profile (m)
      S_a = A_a Ω_c² / ((Ω² + Ω_r²)(Ω² + Ω_c²))            alignment (m)
      S_c = (A_v/b²) Ω_c² Ω² / ((Ω² + Ω_r²)(Ω² + Ω_c²)(Ω² + Ω_s²))   cross level
      S_g = A_g Ω_c² Ω² / ((Ω² + Ω_r²)(Ω² + Ω_c²)(Ω² + Ω_s²))        gauge (m)

  S_c has the units 1/(rad/m): it is the PSD of the cross-level *angle* θ (rad), so the
  height difference Δz = 2b·θ has ``S_Δz = (2b)²·S_c``.
* ``chinese``: TB/T 3352-2014 (ballastless track, 300–350 km/h), S(f) = A·f^(−n) in
  mm²/(1/m), f in 1/m, piecewise between the tabulated break points of the standard;
  cross level there is a height difference (mm). Valid for 2–200 m.

Generation (spectral representation, Shinozuka & Jan 1972, J. Sound Vib. 25:111–128):
``r(x) = Σ_k a_k cos(Ω_k (x − x0) + φ_k)`` with ``a_k = sqrt(2 S(Ω_k) ΔΩ)`` on the grid
``Ω_k = k·ΔΩ`` inside the wavelength band, phases φ_k uniform on [0, 2π) from
``numpy.random.Generator(PCG64(seed))`` (drawn for the channels in the order vertical,
cross level, alignment, gauge). The sum is evaluated by one inverse real FFT on a grid of
step λ_min/16 (values and exact slopes), and :meth:`Irregularity.evaluate` interpolates
with cubic Hermite polynomials (C¹; relative interpolation error ≈ 6e-5 at λ_min).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import kernels

CHANNELS = ("vertical", "cross_level", "alignment", "gauge")
RAILS = ("z_left", "z_right", "y_left", "y_right")
SPECTRA = ("none", "german_low", "german_high", "chinese", "file")
B_HALF = 0.75  # m, half the distance between the rails' contact points (German S_c's b)
_MAX_GRID = 2**24


@dataclass(frozen=True)
class GermanSpectrum:
    """Parameters of the German high-speed spectra (A in m·rad, Ω in rad/m, b in m)."""

    A_v: float
    A_a: float
    A_g: float
    Omega_c: float = 0.8246
    Omega_r: float = 0.0206
    Omega_s: float = 0.438
    b: float = B_HALF

    def psd(self, channel: str, Omega: np.ndarray) -> np.ndarray:
        """One-sided PSD (m²/(rad/m)) of ``channel`` at Ω (rad/m); cross level as Δz (m)."""
        W2 = np.asarray(Omega, dtype=float) ** 2
        base = self.Omega_c**2 / ((W2 + self.Omega_r**2) * (W2 + self.Omega_c**2))
        if channel == "vertical":
            return self.A_v * base
        if channel == "alignment":
            return self.A_a * base
        high = base * W2 / (W2 + self.Omega_s**2)
        if channel == "cross_level":
            return (2 * self.b) ** 2 * (self.A_v / self.b**2) * high
        if channel == "gauge":
            return self.A_g * high
        raise ValueError(f"unknown channel {channel!r}; expected one of {CHANNELS}")


GERMAN_LOW = GermanSpectrum(A_v=4.032e-7, A_a=2.119e-7, A_g=5.32e-8)
GERMAN_HIGH = GermanSpectrum(A_v=1.080e-6, A_a=6.125e-7, A_g=1.032e-7)


@dataclass(frozen=True)
class PowerLawSpectrum:
    """Piecewise power law S(f) = A_i·f^(−n_i) (mm²/(1/m)), segment i for f_(i−1) ≤ f < f_i."""

    A: dict[str, tuple[float, ...]]
    n: dict[str, tuple[float, ...]]
    f_break: dict[str, tuple[float, ...]]

    def psd(self, channel: str, Omega: np.ndarray) -> np.ndarray:
        """One-sided PSD (m²/(rad/m)) at Ω (rad/m): S(Ω) = S(f)·1e-6 / (2π), f = Ω/(2π)."""
        if channel not in self.A:
            raise ValueError(f"unknown channel {channel!r}; expected one of {CHANNELS}")
        f = np.asarray(Omega, dtype=float) / (2 * np.pi)
        seg = np.searchsorted(np.asarray(self.f_break[channel]), f, side="right")
        A = np.asarray(self.A[channel])[seg]
        n = np.asarray(self.n[channel])[seg]
        with np.errstate(divide="ignore"):
            return A * f ** (-n) * 1e-6 / (2 * np.pi)


CHINESE = PowerLawSpectrum(  # TB/T 3352-2014 (ballastless track, 300–350 km/h)
    A={"vertical": (1.0544e-5, 3.5588e-3, 1.9784e-2, 3.9488e-4),
       "alignment": (3.9513e-3, 1.1047e-2, 7.5633e-4),
       "cross_level": (3.6148e-3, 4.3685e-2, 4.5867e-3),
       "gauge": (5.4978e-2, 5.0701e-3, 1.8778e-4)},
    n={"vertical": (3.3891, 1.9271, 1.3643, 3.4516),
       "alignment": (1.8670, 1.5354, 2.8171),
       "cross_level": (1.7278, 1.0461, 2.0939),
       "gauge": (0.8282, 1.9037, 4.5948)},
    f_break={"vertical": (0.0187, 0.0474, 0.1533),
             "alignment": (0.0450, 0.1234),
             "cross_level": (0.0258, 0.1163),
             "gauge": (0.1090, 0.2938)},
)

_SPECTRA: dict[str, GermanSpectrum | PowerLawSpectrum] = {
    "german_low": GERMAN_LOW, "german_high": GERMAN_HIGH, "chinese": CHINESE}


def spectrum_psd(spectrum: str, channel: str, Omega: np.ndarray) -> np.ndarray:
    """Target one-sided PSD (m²/(rad/m)) of a named spectrum's channel at Ω (rad/m)."""
    if spectrum not in _SPECTRA:
        raise ValueError(f"spectrum {spectrum!r} has no PSD; expected one of {list(_SPECTRA)}")
    return _SPECTRA[spectrum].psd(channel, Omega)


def _rails_from_channels(ch: np.ndarray) -> np.ndarray:
    """(4, ...) channels [z_v, Δz, y_a, g] → rails [z_left, z_right, y_left, y_right]."""
    zv, dz, ya, g = ch
    return np.stack([zv - dz / 2, zv + dz / 2, ya - g / 2, ya + g / 2])


class Irregularity:
    """Irregularity of the left and right rail along x, sampled on a grid and interpolated.

    Build with :meth:`from_params`, :meth:`from_spectrum`, :meth:`from_arrays` or
    :meth:`none`; then call :meth:`evaluate` as often as needed (no state changes).
    """

    def __init__(self, x: np.ndarray | None, values: np.ndarray | None,
                 slopes: np.ndarray | None) -> None:
        """``x`` (n,) strictly increasing grid (m); ``values``, ``slopes`` (4, n) for RAILS
        in m and m/m. ``x = None`` is the perfect track (zeros everywhere)."""
        self.x, self.values, self.slopes = x, values, slopes

    # ------------------------------------------------------------------ constructors
    @classmethod
    def none(cls) -> Irregularity:
        """A perfect track: every channel and slope is zero for every x."""
        return cls(None, None, None)

    @classmethod
    def from_params(cls, params: dict, x_range: tuple[float, float],
                    profile: dict[str, np.ndarray] | None = None) -> Irregularity:
        """From an ``[irregularity]`` parameter dict (already validated by the scenario).

        Keys: ``spectrum`` (one of SPECTRA), ``seed`` (int ≥ 0), ``wavelength_min``,
        ``wavelength_max`` (m), ``amplitude_scale`` (−, default 1). ``spectrum = "file"``
        takes the arrays in ``profile`` (the result of :func:`read_csv_profile` on
        ``params["file"]``, read by the caller: model code does no file I/O).
        ``x_range`` = (x0, x1) (m): the span the wheels travel over.
        """
        name = params.get("spectrum", "none")
        scale = float(params.get("amplitude_scale", 1.0))
        if not (math.isfinite(scale) and scale >= 0):
            raise ValueError(f"amplitude_scale must be finite and >= 0, got {scale!r}")
        if name == "none":
            return cls.none()
        if name == "file":
            if profile is None:
                raise ValueError("spectrum = 'file': pass profile=read_csv_profile(file)")
            arr = {k: scale * np.asarray(profile[k], dtype=float) for k in RAILS}
            irr = cls.from_arrays(np.asarray(profile["x"], dtype=float), **arr)
            (a, b), (x0, x1) = irr.x_range, x_range
            if a > x0 or b < x1:
                raise ValueError(f"irregularity file: column 'x' covers [{a}, {b}] m, not the "
                                 f"range [{x0}, {x1}] m the wheels travel over")
            return irr
        if name not in _SPECTRA:
            raise ValueError(f"spectrum must be one of {SPECTRA}, got {name!r}")
        return cls.from_spectrum(
            name, x_range, seed=params.get("seed", 0),
            wavelength_min=float(params.get("wavelength_min", 1.0)),
            wavelength_max=float(params.get("wavelength_max", 80.0)),
            amplitude_scale=scale)

    @classmethod
    def from_spectrum(cls, spectrum: str, x_range: tuple[float, float], *, seed: int,
                      wavelength_min: float = 1.0, wavelength_max: float = 80.0,
                      amplitude_scale: float = 1.0) -> Irregularity:
        """Random profiles of a named spectrum over ``x_range`` (m), wavelengths in
        [wavelength_min, wavelength_max] (m). Same seed → same profile (PCG64)."""
        if spectrum not in _SPECTRA:
            raise ValueError(f"spectrum must be one of {list(_SPECTRA)}, got {spectrum!r}")
        lo, hi = float(wavelength_min), float(wavelength_max)
        if not (math.isfinite(lo) and lo > 0):
            raise ValueError(f"wavelength_min must be positive, got {wavelength_min!r}")
        if not (math.isfinite(hi) and hi > lo):
            raise ValueError(f"wavelength_max ({wavelength_max!r}) must exceed "
                             f"wavelength_min ({wavelength_min!r})")
        x0, x1 = (float(v) for v in x_range)
        if not x1 > x0:
            raise ValueError(f"x_range must be increasing, got {x_range!r}")
        if isinstance(seed, bool) or int(seed) != seed or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        if not (math.isfinite(amplitude_scale) and amplitude_scale >= 0):
            raise ValueError(f"amplitude_scale must be finite and >= 0, got {amplitude_scale!r}")
        dx = lo / 16.0
        # Period ≥ the range and ≥ 8 λ_max, so the longest waves get ≥ 8 lines per octave.
        n = 1 << max(4, math.ceil(math.log2(max(x1 - x0, 8.0 * hi) / dx)))
        if n > _MAX_GRID:
            raise ValueError(f"wavelength_min = {lo} m over {x1 - x0:.6g} m needs {n} grid "
                             "points; raise wavelength_min or shorten the range")
        dW = 2 * np.pi / (n * dx)
        W = dW * np.arange(n // 2 + 1)
        band = (W >= 2 * np.pi / hi) & (W <= 2 * np.pi / lo)
        rng = np.random.Generator(np.random.PCG64(int(seed)))
        phase = rng.uniform(0.0, 2 * np.pi, size=(len(CHANNELS), W.size))
        spec = _SPECTRA[spectrum]
        amp = np.zeros((len(CHANNELS), W.size))
        for c, ch in enumerate(CHANNELS):
            amp[c, band] = np.sqrt(2.0 * spec.psd(ch, W[band]) * dW)
        # irfft(X)[j] = Σ_k a_k cos(Ω_k·j·dx + φ_k) for X_k = (n/2)·a_k·exp(iφ_k), 0 < k < n/2.
        X = 0.5 * n * amplitude_scale * amp * np.exp(1j * phase)
        j = np.arange(math.ceil((x1 - x0) / dx) + 1) % n  # the sum is n·dx-periodic
        vals = np.fft.irfft(X, n)[:, j]
        slopes = np.fft.irfft(1j * W * X, n)[:, j]
        return cls(x0 + dx * np.arange(j.size), _rails_from_channels(vals),
                   _rails_from_channels(slopes))

    @classmethod
    def from_arrays(cls, x: np.ndarray, z_left: np.ndarray, z_right: np.ndarray,
                    y_left: np.ndarray, y_right: np.ndarray) -> Irregularity:
        """From sampled rail profiles (m) at strictly increasing ``x`` (m), all shape (n,),
        n ≥ 2; interpolated by a not-a-knot cubic spline (linear for n = 2)."""
        from scipy.interpolate import CubicSpline

        x = np.asarray(x, dtype=float)
        cols = {"z_left": z_left, "z_right": z_right, "y_left": y_left, "y_right": y_right}
        if x.ndim != 1 or x.size < 2:
            raise ValueError("irregularity column 'x' needs at least 2 samples")
        if not np.all(np.isfinite(x)) or np.any(np.diff(x) <= 0):
            raise ValueError("irregularity column 'x' must be finite and strictly increasing")
        vals = np.empty((4, x.size))
        for c, (name, v) in enumerate(cols.items()):
            v = np.asarray(v, dtype=float)
            if v.shape != x.shape:
                raise ValueError(f"irregularity column {name!r} has the shape {v.shape}; it "
                                 f"must have the shape of 'x' {x.shape}")
            bad = np.flatnonzero(~np.isfinite(v))
            if bad.size:
                i = int(bad[0])
                raise ValueError(f"irregularity column {name!r} = {v[i]} at x = {x[i]:g} m "
                                 f"(sample {i + 1} of {v.size}; {bad.size} such): values must "
                                 "be finite numbers (m)")
            vals[c] = v
        if x.size == 2:
            slopes = np.repeat((np.diff(vals, axis=1) / np.diff(x)), 2, axis=1)
        else:
            slopes = CubicSpline(x, vals, axis=1).derivative()(x)
        return cls(x, vals, slopes)

    # ------------------------------------------------------------------ evaluation
    @property
    def x_range(self) -> tuple[float, float]:
        """(x0, x1) (m) where the profile is defined; (−inf, inf) for the perfect track."""
        if self.x is None:
            return (-math.inf, math.inf)
        return float(self.x[0]), float(self.x[-1])

    def arrays(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The profiles of RAILS at positions ``x`` (m, shape (n,)) and their slopes: two
        arrays (4, n) in m and m/m (what :meth:`evaluate` returns, without the dict).
        Raises ValueError for x outside :attr:`x_range`."""
        x = np.ascontiguousarray(x, dtype=float)
        if self.x is None:
            return np.zeros((4, x.size)), np.zeros((4, x.size))
        xs = self.x
        if not (np.isfinite(x).all() and x.min() >= xs[0] and x.max() <= xs[-1]):
            raise ValueError(f"irregularity evaluated outside its range [{xs[0]}, {xs[-1]}] m")
        assert self.values is not None and self.slopes is not None
        return kernels.hermite_profile(xs, self.values, self.slopes, x)

    def evaluate(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """Rail irregularities at positions ``x`` (m, any shape).

        Returns arrays of x's shape: ``z_left``, ``z_right``, ``y_left``, ``y_right`` (m) and
        their slopes ``z_left_dx`` … ``y_right_dx`` (m/m); a wheel at speed v sees the rail
        move at ``v·slope``. Raises ValueError for x outside :attr:`x_range`.
        """
        x = np.asarray(x, dtype=float)
        val, der = self.arrays(x.ravel())
        out = {}
        for c, name in enumerate(RAILS):
            out[name] = val[c].reshape(x.shape)
            out[name + "_dx"] = der[c].reshape(x.shape)
        return out


def read_csv_profile(path: str) -> dict[str, np.ndarray]:
    """Read a measured profile: CSV with a header naming ``x, z_left, z_right, y_left,
    y_right`` (m; any order, extra columns ignored, ``#`` comment lines allowed).

    Returns a dict of 1-D arrays for :meth:`Irregularity.from_arrays`. Raises ValueError
    naming the file, the line and the column: a missing column, a row with another number
    of values than the header, a non-numeric or non-finite value, a non-increasing x.
    """
    try:
        with open(path, encoding="utf-8") as fh:
            lines = [(n, ln) for n, ln in enumerate(fh, start=1)
                     if ln.strip() and not ln.lstrip().startswith("#")]
    except UnicodeDecodeError as err:
        raise ValueError(f"{path}: not a text (UTF-8) CSV file ({err.reason} at byte "
                         f"{err.start})") from err
    if not lines:
        raise ValueError(f"{path}: empty irregularity file")
    header = [h.strip() for h in lines[0][1].split(",")]
    needed = ("x",) + RAILS
    for name in needed:
        if name not in header:
            raise ValueError(f"{path}: missing column {name!r} (header: {header})")
    rows = []
    for n, ln in lines[1:]:
        cells = ln.split(",")
        if len(cells) != len(header):
            raise ValueError(f"{path}, line {n}: {len(cells)} values, but the header has "
                             f"{len(header)} columns ({', '.join(header)})")
        row = []
        for name, cell in zip(header, cells):
            try:
                value = float(cell)
            except ValueError:
                raise ValueError(f"{path}, line {n}, column {name!r}: non-numeric value "
                                 f"{cell.strip()!r}") from None
            if name in needed and not math.isfinite(value):
                raise ValueError(f"{path}, line {n}, column {name!r} = {cell.strip()}: values "
                                 "must be finite numbers (m)")
            row.append(value)
        rows.append(row)
    if len(rows) < 2:
        raise ValueError(f"{path}: {len(rows)} data rows; at least 2 are needed")
    data = np.array(rows)
    out = {name: data[:, header.index(name)] for name in needed}
    steps = np.diff(out["x"])
    if np.any(steps <= 0):
        k = int(np.flatnonzero(steps <= 0)[0])
        raise ValueError(f"{path}, line {lines[k + 2][0]}: x = {out['x'][k + 1]:g} m does not "
                         f"exceed the previous x = {out['x'][k]:g} m (column 'x' must be "
                         "strictly increasing)")
    return out


def write_csv_profile(path: str, x: np.ndarray, profile: dict[str, np.ndarray]) -> None:
    """Write rail profiles (m) at ``x`` (m) in the format :func:`read_csv_profile` reads."""
    cols = [np.asarray(x, dtype=float)] + [np.asarray(profile[k], dtype=float) for k in RAILS]
    np.savetxt(path, np.column_stack(cols), delimiter=",", header=",".join(("x",) + RAILS),
               comments="", fmt="%.17g")


#: length (m) over which the irregularity is faded in ahead of the train's start position,
#: so that a train set down in static equilibrium does not start with a velocity jump
FADE_IN_LENGTH = 20.0


class FadeIn:
    """An irregularity ``profile`` faded in by a smooth ramp w(x): 0 before x0, 1 after
    x0 + length (w = sin² of the position in the ramp); slopes by the product rule. Called
    like :meth:`Irregularity.evaluate` (a dict of profiles and ``*_dx`` slopes); ``arrays``
    like :meth:`Irregularity.arrays`."""

    def __init__(self, profile: Irregularity, x0: float, length: float = FADE_IN_LENGTH
                 ) -> None:
        self.profile, self.x0, self.length = profile, float(x0), float(length)

    def _ramp(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if x.size and x.min() >= self.x0 + self.length:     # past the ramp: w = 1, w' = 0
            return np.ones(x.shape), np.zeros(x.shape)
        s = np.clip((x - self.x0) / self.length, 0.0, 1.0)
        w = np.sin(0.5 * np.pi * s) ** 2
        inside = (s > 0) & (s < 1)
        dw = np.where(inside, 0.5 * np.pi / self.length * np.sin(np.pi * s), 0.0)
        return w, dw

    def __call__(self, x: np.ndarray) -> dict[str, np.ndarray]:
        x = np.asarray(x, dtype=float)
        w, dw = self._ramp(x)
        d = self.profile.evaluate(x)
        out = {}
        for k, val in d.items():
            if k.endswith("_dx"):
                out[k] = w * val + dw * d[k[:-3]]
            else:
                out[k] = w * val
        return out

    def arrays(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(values, slopes), each (4, n), of RAILS at x (n,), faded in."""
        x = np.asarray(x, dtype=float)
        w, dw = self._ramp(x)
        val, der = self.profile.arrays(x)
        return w * val, w * der + dw * val


def fade_in(profile: Irregularity, x0: float, length: float = FADE_IN_LENGTH) -> FadeIn:
    """``profile`` multiplied by a smooth ramp w(x): 0 before x0, 1 after x0 + length
    (:class:`FadeIn`)."""
    return FadeIn(profile, x0, length)
