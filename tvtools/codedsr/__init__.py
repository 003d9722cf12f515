"""Optimal coded sampling for temporal super-resolution (paper 002:
Agrawal, Gupta, Veeraraghavan, Narasimhan).

N cameras share a frame time T cut into N slots; camera i integrates the
slots where its code (row i of the 0/1 code matrix C) has a 1. Per frame
time, ``u = C s + n``: each block of N camera frames inverts on its own into
N sub-frames at N x the rate, with mean square error ``sigma^2 F``,
``F = trace((C^T C)^-1) / N``, least for S-matrices (``4N/(N+1)^2``).

API (numpy arrays; units: intensities linear in units of white, time in
seconds; frames indexed (row, column[, channel])):

* codes and noise factors: :func:`codes_to_matrix`, :func:`check_codes`,
  :func:`noise_factor`, :func:`db`, :func:`smatrix`, :func:`hadamard`,
  :func:`point_matrix`, :func:`box_matrix`, :func:`triangular_matrix`,
  :func:`read_code_file`, :func:`write_code_file`;
* search: :func:`find_codes`, :func:`exhaustive`, :func:`greedy`
  (-> :class:`SearchResult`);
* 002 Fig. 3: :func:`noise_vs_n`, :func:`noise_vs_k`;
* simulation through the replay driver: :func:`open_simulation`,
  :func:`simulate`, :class:`ArrayReader`;
* reconstruction: :class:`CodedSolver`, :class:`BoxSolver`,
  :func:`reconstruct_stream`, :func:`mix`;
* calibration: :func:`calibrate`, :func:`estimate_homography`,
  :func:`fit_homography`, :func:`fit_color_transform`.

``docs/CODEDSR.md`` has the method, the normalisation and the noise model.
"""

# Submodules load on first use (PEP 562), so ``tv-codedsr --help`` stays fast.
_WHERE = {
    "align": ("calibrate", "estimate_homography", "fit_color_transform", "fit_homography", "homography_maps", "warp"),
    "analysis": ("noise_vs_k", "noise_vs_n"),
    "matrices": ("box_matrix", "check_codes", "codes_to_matrix", "db", "matrix_to_codes", "noise_factor",
                 "point_matrix", "read_code_file", "smatrix_bound", "triangular_matrix", "write_code_file"),
    "reconstruct": ("BoxSolver", "CodedSolver", "ReconstructOptions", "mix", "reconstruct_stream"),
    "search": ("SearchResult", "exhaustive", "find_codes", "greedy", "hadamard", "smatrix"),
    "simulate": ("ArrayReader", "open_simulation", "simulate"),
}
_MODULE_OF = {name: mod for mod, names in _WHERE.items() for name in names}
__all__ = sorted(_MODULE_OF)


def __getattr__(name):
    mod = _MODULE_OF.get(name)
    if mod is None:
        raise AttributeError(f"module 'tvtools.codedsr' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(f"{__name__}.{mod}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
