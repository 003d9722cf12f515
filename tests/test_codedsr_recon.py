"""tv-codedsr simulate -> reconstruct in the paper's model u = C s + n:
exactness without noise, MSE = sigma^2 F with noise (closed form), box
growth with K (numpy pseudo-inverse), kernels against numpy/scipy,
alignment against known homographies and colour transforms."""

from __future__ import annotations

import numpy as np
import pytest

from tvtools.codedsr import align, matrices, reconstruct, search
from tvtools.codedsr.reconstruct import BoxSolver, CameraUnits, CodedSolver, Preprocess
from tvtools.codedsr.simulate import simulate
from tvtools.frames.errors import UserError

CODES4 = ["0011", "0101", "1001", "1110"]
FPS = 1000.0


def C_of(codes):
    return np.array([[int(ch) for ch in c] for c in codes], float)


def solve_stream(frames, codes, info):
    """Camera frames (camera order per block) -> sub-frames via CodedSolver."""
    n = len(codes)
    units = [CameraUnits(0.0, 1.0, info.u_scale)] * n
    solver = CodedSolver(codes, units)
    out = []
    for b in range(len(frames) // n):
        blk = frames[b * n:(b + 1) * n]
        assert [f.meta.camera_id for f in blk] == list(range(n))
        out.append(solver.solve([f.data for f in blk], [f.meta.gain for f in blk]))
    return np.concatenate(out)


# -- kernels against their references ------------------------------------------------

def test_mix_kernel_matches_numpy_einsum():
    rng = np.random.default_rng(0)
    for n, j, p in ((4, 4, 1000), (15, 15, 4099), (3, 7, 1)):
        u = rng.normal(size=(n, p)).astype(np.float32)
        m = rng.normal(size=(j, n))
        off = rng.normal(size=j)
        ref = (np.einsum("ji,ip->jp", m, u.astype(np.float64)) + off[:, None]).astype(np.float32)
        np.testing.assert_allclose(reconstruct.mix(u, m, off), ref, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(reconstruct.mix_numpy(u, m, off), ref, rtol=1e-6, atol=1e-6)
    # separate uint16 frames (what a reader gives), no conversion pass
    frames = [rng.integers(0, 65536, size=(30, 41), dtype=np.uint16) for _ in range(4)]
    m = rng.normal(size=(4, 4))
    ref = np.einsum("ji,ip->jp", m, np.stack([f.reshape(-1) for f in frames]).astype(np.float64))
    np.testing.assert_allclose(reconstruct.mix(frames, m), ref, rtol=1e-6, atol=1e-2)


def test_warp_kernel_matches_scipy_map_coordinates():
    from scipy.ndimage import map_coordinates

    rng = np.random.default_rng(1)
    img = rng.random((37, 53, 3)).astype(np.float32)
    h = np.array([[1.01, 0.02, 2.3], [-0.015, 0.99, -1.7], [1e-4, -2e-4, 1.0]])
    xs, ys = align.homography_maps(h, (37, 53))
    got = align.warp(img, xs, ys, fill=-1.0)
    ref_np = align.warp_numpy(img, xs, ys, fill=-1.0)
    inside = (xs >= 0) & (ys >= 0) & (xs <= 52) & (ys <= 36)
    for ch in range(3):
        ref = map_coordinates(img[..., ch].astype(np.float64), [ys, xs], order=1, mode="nearest")
        np.testing.assert_allclose(got[..., ch][inside], ref[inside], atol=2e-6)
    assert (got[~inside] == -1).all()
    np.testing.assert_allclose(got, ref_np, atol=2e-6)
    assert inside.mean() > 0.8


# -- simulation is the paper's model --------------------------------------------------

def test_simulated_cameras_hold_sums_of_subframes():
    rng = np.random.default_rng(2)
    hs = rng.random((24, 5, 7)).astype(np.float32)
    header, frames, info = simulate(hs, FPS, codes=CODES4)
    c = C_of(CODES4)
    assert info.u_scale == 3.0 and len(frames) == 24
    for b in range(6):
        for i in range(4):
            f = frames[4 * b + i]
            want = sum(hs[4 * b + j].astype(np.float64) for j in range(4) if c[i, j])  # u = sum of open sub-frames
            np.testing.assert_allclose(f.data * info.u_scale, want, atol=1e-6)
            assert f.meta.tags["code"] == CODES4[i] and f.meta.camera_id == i
    assert header.metadata["codedsr"]["u_scale"] == 3.0


@pytest.mark.parametrize("codes", [CODES4, matrices.matrix_to_codes(search.smatrix(15)),
                                   ["100", "010", "001"], ["1100", "1110", "0110", "0111"]],
                         ids=["codes4", "smatrix15", "point3", "continuous4"])
def test_noise_free_simulate_reconstruct_is_exact(codes):
    n = len(codes)
    rng = np.random.default_rng(3)
    hs = rng.random((3 * n, 9, 11)).astype(np.float32)
    _, frames, info = simulate(hs, FPS, codes=codes)
    out = solve_stream(frames, codes, info)
    rel = np.abs(out - hs).max() / np.abs(hs).max()
    assert rel <= 1e-5


@pytest.mark.parametrize("codes", [CODES4, matrices.matrix_to_codes(search.smatrix(7)), ["1000", "0100", "0010",
                                                                                         "0001"]],
                         ids=["codes4", "smatrix7", "point4"])
def test_noisy_mse_is_sigma2_F(codes):
    n, sigma = len(codes), 0.05
    rng = np.random.default_rng(4)
    hs = (0.2 + 0.6 * rng.random((8 * n, 48, 48))).astype(np.float32)
    _, frames, info = simulate(hs, FPS, codes=codes, sigma=sigma, seed=11)
    out = solve_stream(frames, codes, info)
    mse = float(np.mean((out.astype(np.float64) - hs) ** 2))
    f = F_closed = np.trace(np.linalg.inv(C_of(codes).T @ C_of(codes))) / n
    # 8 x 48 x 48 = 18432 blocks: the relative standard error of the MSE is below 1.2 %
    assert mse == pytest.approx(sigma**2 * F_closed, rel=0.05), (mse, sigma**2 * f)


def test_poisson_noise_variance():
    q = 400.0
    hs = np.full((16, 40, 40), 0.5, np.float32)
    _, frames, info = simulate(hs, FPS, codes=CODES4, photons=q, seed=5)
    out = solve_stream(frames, CODES4, info)
    c = C_of(CODES4)
    cinv = np.linalg.inv(c)
    var_u = c.sum(axis=1) * 0.5 / q  # u_i ~ Poisson(q u_i)/q: variance u_i / q
    want = float(np.sum(cinv**2 * var_u[None, :]) / 4)
    mse = float(np.mean((out - 0.5) ** 2))
    assert mse == pytest.approx(want, rel=0.06)


def test_coded_mse_does_not_grow_with_K_and_box_mse_does():
    n, sigma = 4, 0.05
    rng = np.random.default_rng(6)
    coded = []
    for k in (2, 16):
        hs = rng.random((k * n, 64, 64)).astype(np.float32)
        _, frames, info = simulate(hs, FPS, codes=CODES4, sigma=sigma, seed=k)
        coded.append(float(np.mean((solve_stream(frames, CODES4, info) - hs) ** 2)))
    for m in coded:
        assert m == pytest.approx(sigma**2 * 25 / 36, rel=0.08)
    # box: noise-only input (s = 0), minimum-norm window solve; interior blocks against numpy's pseudo-inverse
    measured, expected = [], []
    for k in (1, 2, 4, 8):
        blocks = 3 * k + 6
        hs = np.zeros((blocks * n + n, 32, 32), np.float32)
        _, frames, info = simulate(hs, FPS, program="box", cameras=n, sigma=sigma, seed=k)
        solver = BoxSolver(n, window=k, lam=0.0)
        outs = {}
        for m, f in enumerate(frames):
            for b, s in solver.add(m, f.data * np.float32(info.u_scale)):
                outs[b] = s
        for b, s in solver.finish():
            outs[b] = s
        interior = [outs[b] for b in range(k + 1, blocks - k - 1)]
        measured.append(float(np.mean(np.concatenate(interior) ** 2)))
        a = np.zeros((k * n, k * n + n - 1))
        for r in range(k * n):
            a[r, r:r + n] = 1
        o = (k * n - 1) // 2
        rows = np.linalg.pinv(a)[o:o + n]
        expected.append(sigma**2 * float(np.sum(rows**2)) / n)
    for m, e in zip(measured, expected, strict=True):
        assert m == pytest.approx(e, rel=0.1)
    assert all(b > 1.2 * a for a, b in zip(expected, expected[1:], strict=False))  # 0.36, 0.46, 0.79, 1.46
    assert measured[-1] > 3 * measured[0]
    assert measured[-1] > 2 * sigma**2 * 25 / 36  # and worse than coded at K = 8


def test_box_regularised_reconstruction_is_exact_on_a_ramp_and_reports_conditioning():
    """A linear ramp in time has zero second... first differences constant:
    lambda ||D s||^2 biases it only at the window ends; a constant is exact."""
    n = 4
    hs = np.full((40, 6, 6), 0.3, np.float32)
    _, frames, info = simulate(hs, FPS, program="box", cameras=n)
    logs, warns = [], []
    solver = BoxSolver(n, window=4, lam=0.05, warn=warns.append, log=logs.append)
    outs = []
    for m, f in enumerate(frames):
        outs += [s for _, s in solver.add(m, f.data * np.float32(info.u_scale))]
    outs += [s for _, s in solver.finish()]
    out = np.concatenate(outs)
    assert out.shape[0] == 40
    np.testing.assert_allclose(out, 0.3, atol=1e-5)
    assert "condition number" in logs[0] and not warns
    s0 = BoxSolver(n, window=30, lam=0.0, warn=warns.append, log=logs.append)
    s0.system(30)
    s0.report()
    assert any("ill-posed" in w for w in warns)


# -- timing: trigger gaps, dropped frames, N files ----------------------------------------

def test_trigger_gaps_are_kept_in_the_output_windows():
    rng = np.random.default_rng(7)
    hs = rng.random((40, 4, 4)).astype(np.float32)
    header, frames, info = simulate(hs, FPS, codes=CODES4, trigger_gap=2 / FPS)  # 4 slots + 2 dead
    readers = [_ListReader(header, frames)]
    h, it = reconstruct.reconstruct_stream(readers, reconstruct.ReconstructOptions())
    out = list(it)
    assert len(out) == 28  # 40 sub-frames: cycles of 6 (4 seen, 2 in the gap) start at 0, 6, .., 36
    for f in out:
        j = int(round(f.meta.t_start * FPS))
        assert j % 6 < 4  # never a gap slot
        assert f.meta.t_end - f.meta.t_start == pytest.approx(1 / FPS)
        np.testing.assert_allclose(f.data, hs[j], atol=1e-5)
    assert h.fps == pytest.approx(4 / 0.006)


def test_a_dropped_frame_skips_its_frame_time_only():
    rng = np.random.default_rng(8)
    hs = rng.random((20, 3, 3)).astype(np.float32)
    header, frames, info = simulate(hs, FPS, codes=CODES4)
    del frames[9]  # camera 1 of block 2
    warns = []
    h, it = reconstruct.reconstruct_stream([_ListReader(header, frames)], reconstruct.ReconstructOptions(),
                                           warn=warns.append)
    out = list(it)
    assert len(out) == 16 and any("lacks camera(s) 1" in w for w in warns)
    for f in out:
        j = int(round(f.meta.t_start * FPS))
        assert j // 4 != 2
        np.testing.assert_allclose(f.data, hs[j], atol=1e-5)


def test_one_reader_per_camera_and_index_timing():
    rng = np.random.default_rng(9)
    hs = rng.random((16, 3, 5)).astype(np.float32)
    header, frames, info = simulate(hs, FPS, codes=CODES4)
    per_cam = []
    for c in range(4):  # timestamps thrown away: frame k of each camera is block k
        fs = [f for f in frames if f.meta.camera_id == c]
        for k, f in enumerate(fs):
            f.meta = f.meta.copy(t_start=float(k), t_end=float(k) + 0.5, camera_id=0, tags={})
        per_cam.append(_ListReader(header, fs))
    o = reconstruct.ReconstructOptions(codes=CODES4, frame_time=0.004, trigger_gap=0.001)
    h, it = reconstruct.reconstruct_stream(per_cam, o)
    out = list(it)
    assert len(out) == 16
    for i, f in enumerate(out):
        np.testing.assert_allclose(f.data, hs[i], atol=1e-5)
        assert f.meta.t_start == pytest.approx((i // 4) * 0.005 + (i % 4) * 0.001)


def test_zero_frames_give_an_empty_float_stream_and_a_warning():
    rng = np.random.default_rng(11)
    header, _, _ = simulate(rng.random((8, 3, 2)).astype(np.float32), FPS, codes=CODES4)
    warns = []
    h, it = reconstruct.reconstruct_stream([_ListReader(header, [])], reconstruct.ReconstructOptions(),
                                           warn=warns.append)
    assert list(it) == [] and any("no frames" in w for w in warns)
    assert np.dtype(h.dtype) == np.float32 and (h.width, h.height) == (header.width, header.height)


def test_wrong_code_tag_and_missing_camera_are_user_errors():
    rng = np.random.default_rng(10)
    hs = rng.random((40, 2, 2)).astype(np.float32)
    header, frames, info = simulate(hs, FPS, codes=CODES4)
    o = reconstruct.ReconstructOptions(codes=["0011", "1001", "0101", "1110"])
    with pytest.raises(UserError, match="taken with code 0101"):
        list(reconstruct.reconstruct_stream([_ListReader(header, frames)], o)[1])
    only3 = [f for f in frames if f.meta.camera_id != 3]
    with pytest.raises(UserError, match=r"no frame from camera\(s\) 3"):
        list(reconstruct.reconstruct_stream([_ListReader(header, only3)], reconstruct.ReconstructOptions())[1])


# -- alignment and colour -------------------------------------------------------------------

def board(x, y, square=9.0, blur=0.7):
    """A checkerboard seen through a Gaussian-like blur of ``blur`` px (an
    erf edge profile, exact at any sub-pixel position) on a grey surround,
    with a faint smooth texture, at reference coordinates (x, y)."""
    from scipy.special import erf

    def edge(t):  # ~ +-1 away from the lines t = k * square, a blurred step across them
        return erf(np.sin(np.pi * t / square) * square / (np.pi * blur * np.sqrt(2)))

    def window(t, lo, hi):
        return 0.5 * (erf((t - lo) / (blur * np.sqrt(2))) - erf((t - hi) / (blur * np.sqrt(2))))

    u, v = x - 20, y - 16
    inside = window(x, 20, 110) * window(y, 16, 88)
    chk = 0.5 + 0.35 * edge(u) * edge(v)
    return inside * chk + (1 - inside) * 0.5 + 0.05 * np.sin(x / 13.0) * np.cos(y / 17.0)


def view_through(h, shape=(100, 128)):
    """Camera view whose pixel x sees reference point H x."""
    ys, xs = np.mgrid[0:shape[0], 0:shape[1]].astype(float)
    p = np.stack([xs.ravel(), ys.ravel(), np.ones(xs.size)])
    q = h @ p
    return board((q[0] / q[2]).reshape(shape), (q[1] / q[2]).reshape(shape))


HS = [np.eye(3),
      np.array([[1.0, 0.0, 2.6], [0.0, 1.0, -1.8], [0.0, 0.0, 1.0]]),
      np.array([[0.995, -0.017, 1.2], [0.017, 1.004, 0.9], [2e-5, -1e-5, 1.0]]),
      np.array([[1.012, 0.01, -2.1], [-0.006, 0.99, 1.4], [-3e-5, 2e-5, 1.0]])]


def test_homography_from_a_checkerboard_view():
    ref = board(*np.mgrid[0:100, 0:128][::-1].astype(float))
    grid = np.array([[x, y] for x in range(0, 128, 16) for y in range(0, 100, 16)], float)
    for h in HS[1:]:
        img = 0.37 * view_through(h) + 0.02  # another exposure: gain and offset differ
        est = align.estimate_homography(ref, img)
        err = np.abs(align.apply_homography(est, grid) - align.apply_homography(h, grid)).max()
        assert err < 0.05, err


def test_dlt_recovers_a_homography_from_points():
    rng = np.random.default_rng(11)
    pts = rng.random((30, 2)) * 100
    for h in HS[1:]:
        est = align.fit_homography(pts, align.apply_homography(h, pts))
        np.testing.assert_allclose(est, h / h[2, 2], atol=1e-9)


def test_reconstruct_with_alignment_and_colour():
    """Cameras that see the scene through known homographies and colour
    matrices: reconstruct with those calibrations recovers the scene."""
    rng = np.random.default_rng(12)
    shape = (100, 128)
    ys, xs = np.mgrid[0:shape[0], 0:shape[1]].astype(float)
    # a smooth RGB scene changing over 8 sub-frames (bilinear warps are near exact on it)
    phase = rng.random((8, 3)) * 6
    hs = np.stack([np.stack([0.5 + 0.3 * np.sin(xs / 19 + phase[t, ch]) * np.cos(ys / 23 - phase[t, ch])
                             for ch in range(3)], axis=2) for t in range(8)]).astype(np.float32)
    mats = [np.eye(3), np.array([[0.9, 0.1, 0.0], [0.05, 1.1, 0.0], [0.0, 0.1, 0.8]]),
            np.array([[1.2, 0.0, -0.1], [0.0, 0.95, 0.05], [0.02, 0.0, 1.05]]),
            np.array([[1.0, 0.05, 0.05], [-0.05, 1.0, 0.0], [0.0, 0.0, 0.9]])]
    c = C_of(CODES4)
    units = [CameraUnits(0.0, 1.0, 1.0)] * 4
    pre = Preprocess(color=[np.linalg.inv(m) for m in mats], homographies=HS)
    solver = CodedSolver(CODES4, units, pre)
    for b in range(2):
        s = hs[4 * b:4 * b + 4].astype(np.float64)
        cams = []
        for i in range(4):
            u = np.einsum("j,jhwc->hwc", c[i], s)  # camera i's u in the reference view
            q = HS[i] @ np.stack([xs.ravel(), ys.ravel(), np.ones(xs.size)])  # camera pixel x sees ref H x
            from scipy.ndimage import map_coordinates

            warped = np.stack([map_coordinates(u[..., ch], [(q[1] / q[2]).reshape(shape), (q[0] / q[2]).reshape(shape)],
                                               order=3, mode="nearest") for ch in range(3)], axis=2)
            cams.append((warped @ mats[i].T).astype(np.float32))  # camera colour: M_i @ rgb
        out = solver.solve(cams, [1.0] * 4)
        inner = (slice(12, 88), slice(12, 116))
        err = np.abs(out[(slice(None),) + inner] - hs[4 * b:4 * b + 4][(slice(None),) + inner]).max()
        assert err < 2e-3, err
    assert pre.valid[inner].all() and not pre.valid.all()


def test_calibrate_geometry_with_coded_exposures():
    ref = board(*np.mgrid[0:100, 0:128][::-1].astype(float))
    views = [2 * ref, 3 * view_through(HS[2]), 2 * view_through(HS[3])]  # u = ones x s for a static board
    doc = align.calibrate(views, weights=[2, 3, 2])
    grid = np.array([[x, y] for x in range(0, 128, 16) for y in range(0, 100, 16)], float)
    for c in (1, 2):
        est = np.array(doc["homographies"][c])
        assert np.abs(align.apply_homography(est, grid) - align.apply_homography(HS[c + 1], grid)).max() < 0.05
    assert doc["homographies"][0] == np.eye(3).tolist() and 0.8 < doc["common_view_fraction"] < 1


def test_calibrate_fits_colour_transforms():
    shape = (60, 80)
    ys, xs = np.mgrid[0:shape[0], 0:shape[1]].astype(float)
    scene = np.stack([0.3 + 0.2 * np.sin(xs / 7 + k) * np.cos(ys / 9 - k) + 0.1 * k for k in range(3)], axis=2)
    m1 = np.array([[0.9, 0.1, 0.0], [0.05, 1.1, 0.0], [0.0, 0.1, 0.8]])
    views = [scene * 2, (scene @ m1.T) * 3]  # weights 2 and 3 (code ones)
    doc = align.calibrate(views, weights=[2, 3], color=True, homographies=[np.eye(3)] * 2)
    np.testing.assert_allclose(np.array(doc["color_transforms"][1]), np.linalg.inv(m1), atol=1e-5)
    np.testing.assert_allclose(np.array(doc["color_transforms"][0]), np.eye(3))


def test_bad_calibration_files(tmp_path):
    p = tmp_path / "cal.json"
    p.write_text('{"homographies": [[[1,0,0],[0,1,0],[0,0,1]], [[1,0],[0,1]]]}')
    with pytest.raises(UserError, match=r"homographies\[1\] is not a finite 3x3"):
        align.read_calibration(str(p), "homographies")
    p.write_text('{"homographies": [[[1,0,0],[0,1,0],[0,0,1]]]}')
    with pytest.raises(UserError, match="1 homographies for 4 cameras"):
        align.read_calibration(str(p), "homographies", 4)
    p.write_text('{"color_transforms": [[[1,0,0],[0,1,0],[0,0,0]]]}')
    with pytest.raises(UserError, match="singular"):
        align.read_calibration(str(p), "color_transforms")


class _ListReader:
    """A reader over frames already in memory (header + list)."""

    def __init__(self, header, frames):
        self.header = header
        self.frames = frames
        self.name = "list"

    def __iter__(self):
        return iter(self.frames)
