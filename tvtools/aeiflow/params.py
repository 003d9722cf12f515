"""Solver parameters and the presets (``fast``, ``balanced``, ``accurate``,
``paper``) of both modes.

Units: intensities are normalised to [0, 1] before solving (see
:func:`tvtools.aeiflow.api.normalise`); flows in pixels; ``s`` and the gaps
in units of the long exposure's duration.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

PRESET_NAMES = ("fast", "balanced", "accurate", "paper")


@dataclass(frozen=True)
class Params:
    """Everything the solvers need.

    Energy (Eq. 13 of Sellent et al.; two-frame mode: Zach et al.)::

        E = int rho1 + lam rho2 + alpha (|grad w1| + |grad w2|) + beta |grad s| dx

    Attributes
    ----------
    alpha : float
        TV weight of the flows (paper: in (0, 0.1] for intensities in [0, 1]).
    beta : float
        TV weight of the occlusion time s (paper: [0, 0.5]; 0: pointwise s).
    lam : float
        Weight of the brightness-constancy term Eq. 11 (paper: (0, 1]).
    theta : float
        Coupling of the alternating scheme, as the ROF weight of the TV step
        (Zach et al.'s theta; the pointwise step's quadratic weight is
        1 / (2 theta / alpha)).
    tau : float
        Time step of Chambolle's dual iteration (paper: 0.125; <= 1/4).
    eps : float
        Regularised L1 |z|_eps = sqrt(z^2 + eps^2) of the pointwise descent (paper: 0.001).
    irls : int
        Descent steps (reweighted least squares) per pointwise step.
    levels : int or None
        Pyramid depth; None chooses it from the size and ``max_motion``.
    factor : float
        Pyramid scale factor (paper: 0.5).
    max_motion : float or None
        Expected largest motion, px at full resolution (AEI: per long exposure).
    min_size : int
        Smallest side of the coarsest level when the depth is chosen.
    warps : int
        Warping iterations (re-linearisations) per level (paper: 10).
    iterations : int
        Inner iterations per warp and unknown (paper: 10).
    tol : float
        Inner loop stop: RMS update below ``tol`` px.
    level_tol : float
        Level stop: RMS change over a whole warp below ``level_tol`` px.
    tile_tol : float
        Skip 16x16 tiles whose values changed less than this (px) in the
        last iteration, with their neighbours; < 0 visits every tile.
    median : int
        Radius of the median filter of the flow after each warp (0: none; 2: 5x5).
    spacing : float
        AEI: longest sub-interval of the motion paths in the blur integral, px.
    presmooth : float
        Gaussian sigma applied to the input images (px) before the pyramid.
    s_step : str
        AEI: pointwise step of s, ``"search"`` (exact data term on a grid of
        ``s_grid`` + 1 values, piecewise-linear in between) or ``"descent"``.
    s_grid : int
        Grid intervals of the s search.
    edge, edge_power : float
        TV weight exp(-edge |grad I|^edge_power) (edge = 0: plain TV). AEI:
        w1 on I1's edges, w2 on I2's, moved into the long image's frame by
        the gaps along the current paths.
    edge_gap : float
        AEI: the edge weights of w1 (w2) are used only where tau1 (tau2)
        is at most this (in long exposures); beyond it w1's layer boundary
        in the long image's frame is I1's edge moved by tau1 w1, which the
        current w1 places too poorly near the boundary (measured through
        tv-capture's alternate program, tau1 = 0.77, edge 5: 1.36 -> 2.27 px), so
        plain TV.
    interp : str
        Two-frame warping: ``"cubic"`` (B-spline) or ``"linear"``.
    fuse : float
        AEI with the ``search`` s-step: neighbour fusion after every warp
        (see :func:`tvtools.aeiflow._kernels.aei_fuse`): a pixel near a
        jump of w1 or w2 takes a neighbour's w1 and/or w2 (offsets
        ``fuse_radii`` px along the axes) with its best s when that lowers
        its data score (Eq. 10 + ``fuse_lam`` Eq. 11) below ``fuse`` times
        its own; 0: off (the ``accurate`` preset fuses; on ``balanced`` it
        lowers the error over all pixels but not on the occluded ones).
    fuse_lam : float or None
        Weight of Eq. 11 in the fusion's score (None: ``lam``).
    fuse_cap : float
        Cap on Eq. 11's term in the fusion's score: at a true occlusion Eq. 11
        compares the occluded and the occluding surface, so uncapped it
        favours the wrong layer there.
    fuse_jump : float
        A jump of w1 or w2 between 4-neighbours larger than this (px) makes
        the pixels within max(``fuse_radii``) candidates for fusion.
    fuse_radii : tuple of int
        Offsets of the fusion's neighbours (px).
    static_test : float
        AEI with the ``search`` s-step: the no-motion test (see
        :func:`tvtools.aeiflow.solver._static_test`) at the start of every
        level but the coarsest and, with ``static_warps``, after every
        warp's s step: pixels where w1 = w2 = 0 scores below ``static_test``
        times the current flows (exact data term at the best s, summed over
        a (2 ``static_radius`` + 1)^2 window) take no motion; 0: off. It
        undoes the coarse levels' aliasing on repeated patterns (``fence``).
    static_radius : int
        Half-width of the no-motion test's window (px).
    static_warps : bool
        Also apply the no-motion test after every warp.
    occ_refine : bool
        AEI: the occlusion post-pass after the solve
        (:func:`tvtools.aeiflow.occlusion_refine.refine`: the unseen part of
        a path takes the seen one's motion, tiles of photometrically failing
        pixels re-decided by Eq. 13 among the surrounding motions, a verified
        geodesic fill); only with gaps <= 0.05 long exposures (the
        ``accurate`` preset; docs/AEIFLOW.md "Occlusion post-pass").
    """

    alpha: float = 0.01
    beta: float = 0.1
    lam: float = 0.2
    theta: float = 0.3
    tau: float = 0.125
    eps: float = 0.001
    irls: int = 3
    levels: int | None = None
    factor: float = 0.5
    max_motion: float | None = None
    min_size: int = 16
    warps: int = 5
    iterations: int = 10
    tol: float = 0.002
    level_tol: float = 0.002
    tile_tol: float = 1e-3
    median: int = 0
    spacing: float = 1.0
    presmooth: float = 0.0
    s_step: str = "search"
    s_grid: int = 16
    edge: float = 0.0
    edge_power: float = 0.8
    interp: str = "linear"
    median_every: int = 1
    fuse: float = 0.0
    fuse_lam: float | None = None
    fuse_radii: tuple = (2, 6)
    fuse_cap: float = 1e9
    fuse_jump: float = 0.25
    static_test: float = 0.0
    static_radius: int = 2
    static_warps: bool = False
    edge_gap: float = 0.05
    occ_refine: bool = False

    def replace(self, **changes) -> Params:
        return dataclasses.replace(self, **{k: v for k, v in changes.items() if v is not None})

    def check(self) -> None:
        """ValueError naming the first parameter out of range."""
        if not self.alpha > 0:
            raise ValueError(f"alpha must be positive, got {self.alpha}")
        if not self.beta >= 0:
            raise ValueError(f"beta must be >= 0, got {self.beta}")
        if not self.lam >= 0:
            raise ValueError(f"lambda must be >= 0, got {self.lam}")
        if not self.theta > 0:
            raise ValueError(f"theta must be positive, got {self.theta}")
        if not 0 < self.tau <= 0.25:
            raise ValueError(f"tau must be in (0, 0.25], got {self.tau}")
        if not self.eps > 0:
            raise ValueError(f"eps must be positive, got {self.eps}")
        if not 0 < self.factor < 1:
            raise ValueError(f"the pyramid factor must be in (0, 1), got {self.factor}")
        if self.levels is not None and not 1 <= self.levels <= 20:
            raise ValueError(f"levels must be 1..20, got {self.levels}")
        if self.max_motion is not None and not self.max_motion >= 0:
            raise ValueError(f"max_motion must be >= 0, got {self.max_motion}")
        for name in ("warps", "iterations", "irls"):
            v = getattr(self, name)
            if not 1 <= v <= 10000:
                raise ValueError(f"{name} must be 1..10000, got {v}")
        if not 0 <= self.median <= 3:
            raise ValueError(f"median radius must be 0..3, got {self.median}")
        if not self.spacing > 0:
            raise ValueError(f"spacing must be positive, got {self.spacing}")
        if not 0 <= self.fuse < 1:
            raise ValueError(f"fuse must be in [0, 1), got {self.fuse}")
        if not 0 <= self.static_test <= 1:
            raise ValueError(f"static_test must be in [0, 1], got {self.static_test}")
        if self.tol < 0 or self.level_tol < 0:
            raise ValueError("tolerances must be >= 0")


#: AEI presets. ``paper`` is the paper's configuration: 5 levels, 10 warps,
#: 10 iterations, no early stops, the descent step for s (and no no-motion test).
#: fast and balanced weight the TV of w1 by I1's edges and of w2 by I2's (edge = 3; two-frame mode: 5): a layer
#: boundary of w1 in the long image's frame is where I1 has the boundary (no gap). Over all pixels that helps every
#: preset (5 draws: square accurate 0.236 -> 0.210 px, translate 1.003 -> 0.849), but it smears the covered band at
#: occlusions (accurate occluded: square 1.61 -> 2.07 px, translate 8.96 -> 13.16), so accurate, the preset for the
#: occlusion timing, keeps plain TV (docs/AEIFLOW.md; ``edge=3`` / ``--edge 3`` gives the other trade).
_STATIC = dict(static_test=0.6, static_warps=True)
AEI_PRESETS = {
    "fast": Params(warps=3, iterations=10, irls=1, spacing=1.5, s_grid=8, tol=0.02, level_tol=0.01, tile_tol=0.01,
                   edge=3.0, **_STATIC),
    "balanced": Params(warps=5, iterations=10, irls=1, s_grid=8, tol=0.005, level_tol=0.003, tile_tol=0.003,
                       edge=3.0, **_STATIC),
    "accurate": Params(warps=10, iterations=20, irls=4, spacing=0.5, tol=0.0005, level_tol=0.0005,
                       tile_tol=2e-4, fuse=0.8, fuse_cap=0.02, static_test=0.4, static_warps=True,
                       occ_refine=True),
    "paper": Params(levels=5, warps=10, iterations=10, tol=0.0, level_tol=0.0, tile_tol=-1.0, s_step="descent"),
}

#: Two-frame TV-L1 presets.
_TV = dict(alpha=1 / 40, theta=0.3, tau=0.25, median=2, edge=5.0, interp="cubic")
TVL1_PRESETS = {
    "fast": Params(warps=3, iterations=20, tol=0.02, level_tol=0.01, tile_tol=0.01, median_every=100, **_TV),
    "balanced": Params(warps=5, iterations=30, tol=0.01, level_tol=0.005, tile_tol=0.005, median_every=100, **_TV),
    "accurate": Params(warps=10, iterations=50, tol=0.003, level_tol=0.001, tile_tol=0.001, **_TV),
    "paper": Params(alpha=1 / 40, theta=0.3, tau=0.125, levels=5, warps=10, iterations=10, tol=0.0,
                    level_tol=0.0, tile_tol=-1.0),
}


def preset(mode: str, name: str) -> Params:
    table = AEI_PRESETS if mode == "aei" else TVL1_PRESETS
    try:
        return table[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r} (known: {', '.join(PRESET_NAMES)})") from None
