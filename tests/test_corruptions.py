"""Each corruption against an independent numpy/scipy implementation of its formula."""

import colorsys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import ndimage

from envs import corruptions as C
from envs import filters, noise, wrappers

H = W = 40  # small, and not the camera's 400x300: the scaling is exercised too


@pytest.fixture(scope="module")
def image():
    rng = np.random.default_rng(0)
    smooth = ndimage.gaussian_filter(rng.random((H, W, 3)), (3, 3, 0))
    x = (smooth - smooth.min()) / (smooth.max() - smooth.min())
    return jnp.asarray((40 + 180 * x).astype(np.uint8))  # away from 0 and 255


def f01(img):
    return np.asarray(img, np.float64) / 255.0


def test_speckle_variance_law():
    flat = jnp.full((64, 64, 3), 64, jnp.uint8)  # x = 0.25: clipping negligible
    x = 64 / 255
    for s in (1, 2, 3, 4):
        out = np.concatenate(
            [f01(C.corrupt("speckle_noise", jax.random.PRNGKey(k), flat, s)).ravel() for k in range(4)]
        )
        c = C.SPECKLE_C[s - 1]
        assert out.mean() == pytest.approx(x - 0.5 / 255, abs=0.004)  # uint8 truncation
        assert out.std() == pytest.approx(x * c, rel=0.04)


def test_noise_generator_is_uniform_independent_and_keyed():
    n = 1 << 20
    words = np.asarray(noise.counter_bits(jax.random.PRNGKey(3), n))
    halves = np.concatenate([words >> 16, words & 0xFFFF])
    counts = np.bincount(halves >> 8, minlength=256)  # 256 equiprobable bins
    chi2 = np.sum((counts - 2 * n / 256) ** 2 / (2 * n / 256))
    assert chi2 < 255 + 6 * np.sqrt(2 * 255)  # df 255: mean 255, sd 22.6
    z = np.asarray(noise.fast_normal(jax.random.PRNGKey(3), (n,)))
    other = np.asarray(noise.fast_normal(jax.random.PRNGKey(4), (n,)))
    bound = 5 / np.sqrt(n)
    assert abs(z.mean()) < bound and abs(z.var() - 1) < 0.01
    assert np.mean(np.abs(z) > 2) == pytest.approx(0.0455, abs=0.002)  # normal tails
    assert abs(np.corrcoef(z[:-1], z[1:])[0, 1]) < bound  # neighbours (pixels) independent
    assert abs(np.corrcoef(z[: n // 2], z[n // 2 :])[0, 1]) < bound  # a word's two halves
    assert abs(np.corrcoef(z, other)[0, 1]) < bound  # two frames' keys
    np.testing.assert_array_equal(z, np.asarray(noise.fast_normal(jax.random.PRNGKey(3), (n,))))


def camera_disk(r, alias):
    """ImageNet-C's defocus kernel at camera resolution: a disk, Gaussian-smoothed."""
    half = 8 if r <= 8 else r
    lin = np.arange(-half, half + 1)
    disk = ((lin[None] ** 2 + lin[:, None] ** 2) <= r * r).astype(float)
    ks = 3 if r <= 8 else 5
    g = np.exp(-0.5 * (np.arange(ks) - ks // 2) ** 2 / alias**2)
    return ndimage.convolve(disk / disk.sum(), np.outer(g, g) / g.sum() ** 2, mode="mirror")


def binned(kernel, sy, sx, sub=64):
    """The kernel on observation pixels, by cutting each camera pixel into sub x sub
    sub-pixels and dropping each into the observation pixel that holds its centre (the
    footprint overlap, to 1/sub of a pixel)."""

    def binning(n, scale):
        t = (np.arange(n * sub) + 0.5) / sub - n / 2  # sub-pixel centres, camera px from the middle
        o = np.round(t * scale).astype(int)
        m = np.zeros((2 * np.abs(o).max() + 1, n))
        np.add.at(m, (o + np.abs(o).max(), np.repeat(np.arange(n), sub)), 1.0 / sub)
        return m

    return binning(kernel.shape[0], sy) @ kernel @ binning(kernel.shape[1], sx).T  # mass kept


# The sums of ImageNet-C's defocus kernels (make_imagenet_c.py's disk(): the float32
# aliased disk normalised to 1, then cv2.GaussianBlur, not renormalised), measured with
# OpenCV 4.14 per severity: where the disk reaches its grid's edge (radius 8 and 10)
# the blur's reflect-101 border adds mass, so the original brightens by ~1%.
ORIGINAL_DEFOCUS_SUMS = (1.0, 1.0, 1.0, 1.0129755, 1.0107858)


def opencv_disk(radius, alias):
    """disk() of ImageNet-C step by step: the aliased disk on a 17x17 grid (radius <= 8,
    else 2 radius + 1 wide) normalised to sum 1, then OpenCV's GaussianBlur with ksize 3
    (5 above radius 8) and sigmaX = alias: separable taps w_i ~ exp(-x_i^2 / (2 sigma^2))
    normalised over the ksize taps, OpenCV's default border BORDER_REFLECT_101
    (dcb|abcd|cba, the edge pixel not repeated), and no renormalisation."""
    half = 8 if radius <= 8 else radius
    ksize = 3 if radius <= 8 else 5
    lin = np.arange(-half, half + 1)
    disk = np.array([[float(x * x + y * y <= radius * radius) for x in lin] for y in lin])
    disk /= disk.sum()
    x = np.arange(ksize) - (ksize - 1) / 2
    w = np.exp(-(x**2) / (2 * alias**2))
    w /= w.sum()
    n, r = len(lin), ksize // 2

    def reflect101(i):
        return -i if i < 0 else (2 * (n - 1) - i if i > n - 1 else i)

    rows = np.array(
        [[sum(w[t] * disk[y, reflect101(c + t - r)] for t in range(ksize)) for c in range(n)] for y in range(n)]
    )
    return np.array(
        [[sum(w[t] * rows[reflect101(y + t - r), c] for t in range(ksize)) for c in range(n)] for y in range(n)]
    )


def test_defocus_kernel_is_the_originals_unnormalised_disk():
    for s in C.SEVERITIES:
        radius, alias = C.DEFOCUS[s - 1]
        got = filters.defocus_kernel(radius, alias)
        want = opencv_disk(radius, alias)
        assert got.shape == want.shape == ((17, 17) if radius <= 8 else (2 * radius + 1,) * 2)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
        assert got.sum() == pytest.approx(ORIGINAL_DEFOCUS_SUMS[s - 1], abs=1e-6)
        for size in (40, 56, 224):  # footprint resampling keeps the mass
            assert C._defocus_taps(size, size, s).sum() == pytest.approx(got.sum(), abs=1e-12)


@pytest.mark.parametrize("size", [40, 224])  # shift-add taps everywhere; FFT rows at 2-5
def test_defocus_brightens_grey_by_the_originals_kernel_sum(size):
    # cv2.filter2D of a constant 250 with the original's kernel, both borders
    # reflect-101: 250 x sum everywhere, truncated: 253 and 252 at severities 4 and 5
    # (a renormalised kernel keeps 250, ~3 grey levels darker)
    grey = jnp.full((size, size, 3), 250, jnp.uint8)
    for s in C.SEVERITIES:
        out = np.asarray(C.corrupt("defocus_blur", jax.random.PRNGKey(0), grey, s), int)
        want = int(np.floor(250 * ORIGINAL_DEFOCUS_SUMS[s - 1]))
        if s <= 3:  # sum 1: 250 (the original's float32 kernel sums to 1 - 4e-9, and
            assert np.isin(out, [want - 1, want]).all()  # its truncation gives 249)
        else:
            assert (out == want).all(), (s, np.unique(out))


def test_defocus_kernel_is_the_camera_disk_over_observation_pixels():
    for size in (224, 56):
        sy, sx = size / 300, size / 400
        for s in (1, 3, 5):
            got = filters.resample_kernel(filters.defocus_kernel(*C.DEFOCUS[s - 1]), sy, sx)
            want = binned(camera_disk(*C.DEFOCUS[s - 1]), sy, sx)
            pad = [((a - b) // 2,) * 2 for a, b in zip(want.shape, got.shape)]
            assert min(p[0] for p in pad) >= 0
            np.testing.assert_allclose(np.pad(got, pad), want, atol=0.02 * want.max())


def test_defocus_matches_scipy_convolution(image):
    for s in (1, 5):
        k = binned(camera_disk(*C.DEFOCUS[s - 1]), H / 300, W / 400)
        want = np.stack([ndimage.correlate(f01(image)[..., c], k, mode="mirror") for c in range(3)], -1)
        got = np.asarray(C.corrupt("defocus_blur", jax.random.PRNGKey(0), image, s), int)
        assert np.abs(got - np.floor(np.clip(want, 0, 1) * 255)).max() <= 1


@pytest.mark.parametrize("symmetry", ["none", "up-down", "both"])
@pytest.mark.parametrize("mode,scipy_mode", [("reflect", "mirror"), ("edge", "nearest")])
@pytest.mark.parametrize("rows", [29, 30])
def test_large_kernels_by_row_fft_match_scipy(symmetry, mode, scipy_mode, rows):
    # the path large defocus disks take (224x224 observations; they are symmetric both
    # ways), on small odd-shaped images (the top and bottom halves share the middle row
    # when the height is odd), and the general kernels it also accepts
    rng = np.random.default_rng(1)
    x = rng.random((rows, 37, 3)).astype(np.float32)
    k = rng.random((9, 11))
    if symmetry != "none":
        k = k + k[::-1]
    if symmetry == "both":
        k = k + k[:, ::-1]
    k /= k.sum()
    want = np.stack([ndimage.correlate(x[..., c].astype(np.float64), k, mode=scipy_mode) for c in range(3)], -1)
    got = np.asarray(filters.conv2d_rows_fft(jnp.asarray(x), k, mode))
    np.testing.assert_allclose(got, want, atol=2e-6)


@pytest.mark.parametrize("mode", ["reflect", "edge"])
def test_pad_indices_fill_as_numpy_pads(mode):
    for size, r in ((10, 3), (5, 4), (224, 7)):
        want = np.pad(np.arange(size), r, mode=mode)
        np.testing.assert_array_equal(filters.pad_index(size, r, size + 2 * r, mode), want)


@pytest.mark.parametrize("mode", ["reflect", "edge"])
def test_padded_frames_equal_numpy_pads(mode):
    # the materialised gather the shifted-window sums read: exactly np.pad, under vmap
    x = np.random.default_rng(5).random((2, 9, 7, 3)).astype(np.float32)
    got = np.asarray(jax.jit(jax.vmap(lambda a: filters.padded(a, 3, 2, mode)))(jnp.asarray(x)))
    np.testing.assert_array_equal(got, np.pad(x, ((0, 0), (3, 3), (2, 2), (0, 0)), mode=mode))


def test_fft_sizes_have_small_factors():
    assert [filters.fft_size(n) for n in (236, 238, 241, 256, 7)] == [240, 240, 243, 256, 8]


def test_motion_blur_mass_lies_along_the_drawn_angle():
    impulse = np.zeros((101, 101, 3), np.float32)  # room for the whole streak
    impulse[50, 50] = 1.0
    taps = C.motion_taps(20, 15, 1.0)  # camera resolution: the full 41-pixel streak
    for angle in (-40.0, -10.0, 0.0, 25.0, 45.0):
        out = np.asarray(C.motion_blur_at(jnp.asarray(impulse), taps, jnp.float32(angle)))[..., 0]
        assert out.sum() == pytest.approx(1.0, abs=1e-5)
        rows, cols = np.nonzero(out > 1e-9)
        w = out[rows, cols]
        # the streak's principal direction (x right, y up) is the drawn angle
        dx, dy = cols - 50, 50 - rows
        cov = np.cov(np.stack([dx, dy]), aweights=w)
        direction = np.linalg.eigh(cov)[1][:, -1]
        got = np.degrees(np.arctan2(direction[1], direction[0]))
        got = (got + 90) % 180 - 90
        assert got == pytest.approx(angle, abs=3.0)
        # one-sided: the impulse keeps at least the first tap; the streak runs from it
        # along +angle only (out(p) = sum_k w_k x(p - k u))
        assert out[50, 50] >= taps[0] - 1e-6
        assert np.all(dx * np.cos(np.radians(angle)) + dy * np.sin(np.radians(angle)) >= -0.5)


def test_motion_angle_is_uniform_in_range():
    angles = np.asarray(jax.vmap(C.motion_angle)(jax.random.split(jax.random.PRNGKey(0), 4000)))
    assert angles.min() >= -45 and angles.max() <= 45
    assert abs(angles.mean()) < 1.5 and angles.std() == pytest.approx(90 / np.sqrt(12), rel=0.05)


def test_low_lighting_matches_colorsys(image):
    for s in (1, 3, 5):
        c = C.LOW_LIGHT_C[s - 1]
        want = np.zeros((H, W, 3))
        for i in range(H):
            for j in range(W):
                h, sat, v = colorsys.rgb_to_hsv(*f01(image)[i, j])
                want[i, j] = colorsys.hsv_to_rgb(h, sat, min(max(v - c, 0.0), 1.0))
        got = np.asarray(C.corrupt("low_lighting", jax.random.PRNGKey(0), image, s), int)
        assert np.abs(got - np.floor(want * 255)).max() <= 1


def test_mud_spatter_matches_numpy_for_a_given_layer(image):
    layer = np.asarray(C.liquid_layer(jax.random.PRNGKey(3), H, W, *C.SPATTER[4][:3]))
    _, _, _, thr, s2, _ = C.SPATTER[4]
    layer_t = np.where(layer < thr, 0, layer)
    m = ndimage.gaussian_filter(
        (layer_t > thr).astype(float), (s2 * H / 300, s2 * W / 400), mode="nearest", truncate=4.0
    )
    m = np.where(m < 0.8, 0, m)[..., None]
    want = f01(image) * (1 - m) + m * np.array(C.MUD_RGB)
    got = np.asarray(C.spatter_from_layer(jnp.asarray(f01(image), jnp.float32), jnp.asarray(layer), 5))
    np.testing.assert_allclose(got, want, atol=1e-3)


def test_spatter_layer_keeps_the_camera_statistics():
    # at camera resolution N(loc, scale) blurred by sigma has std scale*||g||; at 40x40
    # the rescaled field must have the same mean and std
    for s in (1, 4):
        loc, scale, sigma = C.SPATTER[s - 1][:3]
        g = np.exp(-0.5 * (np.arange(-int(4 * sigma + 0.5), int(4 * sigma + 0.5) + 1) / sigma) ** 2)
        g /= g.sum()
        want_std = scale * np.sum(g**2)
        fields = np.stack(
            [np.asarray(C.liquid_layer(jax.random.PRNGKey(k), 80, 80, loc, scale, sigma)) for k in range(30)]
        )
        assert fields.mean() == pytest.approx(loc, abs=0.01)
        assert fields.std() == pytest.approx(want_std, rel=0.1)


def test_water_spatter_tints_toward_pale_turquoise(image):
    out = f01(C.corrupt("spatter", jax.random.PRNGKey(1), image, 2)) - f01(image)
    changed = np.abs(out).sum(-1) > 0.02
    assert changed.mean() > 0.005
    d = out[changed].mean(0)  # added light is turquoise: green and blue above red
    assert d[1] > d[0] and d[2] > d[0] and (d >= -1e-3).all()


def test_crack_is_fixed_per_scene(image):
    a = C.corrupt("camera_crack", jax.random.PRNGKey(0), image, 5, scene_id=7)
    b = C.corrupt("camera_crack", jax.random.PRNGKey(9), image, 5, scene_id=7)
    c = C.corrupt("camera_crack", jax.random.PRNGKey(0), image, 5, scene_id=8)
    assert np.array_equal(np.asarray(a), np.asarray(b))  # the frame key does not matter
    assert not np.array_equal(np.asarray(a), np.asarray(c))
    mask = np.asarray(C.crack_mask(7, 224, 224))
    assert 0.01 < mask.mean() < 0.2  # thin lines over part of the view
    diff = np.asarray(a, int) - np.asarray(image, int)
    assert (diff < -20).any() and (diff > 20).any()  # dark cores and bright edges


@pytest.mark.parametrize("name", C.NAMES)
def test_higher_severity_moves_further_from_clean(name, image):
    def dist(s):
        # defocus: the blur, the original's brightening (its kernel's sum, 1.013 at
        # severity 4 and 1.011 at 5) divided out; at 40x40 the blur of 4 and 5 differs
        # less than that brightening does
        mass = C._defocus_taps(H, W, s).sum() if name == "defocus_blur" else 1.0
        return np.mean(
            [
                np.abs(f01(C.corrupt(name, jax.random.PRNGKey(k), image, s, 3)) / mass - f01(image)).mean()
                for k in range(3)
            ]
        )

    d = [dist(s) for s in C.SEVERITIES]
    if name == "spatter":  # two branches: water (1-3) and mud (4-5)
        assert d[0] <= d[1] <= d[2] and d[3] <= d[4] and d[4] > d[0]
    else:
        assert all(a <= b + 1e-9 for a, b in zip(d, d[1:])) and d[4] > d[0]


@pytest.mark.parametrize("name", C.NAMES)
def test_fixed_key_fixed_result_and_uint8(name, image):
    a = C.corrupt(name, jax.random.PRNGKey(5), image, 3)
    b = C.corrupt(name, jax.random.PRNGKey(5), image, 3)
    assert a.dtype == jnp.uint8 and a.shape == image.shape
    assert np.array_equal(np.asarray(a), np.asarray(b))
    batch = jnp.stack([image, image])  # leading axes are vmapped, frames get own keys
    assert C.corrupt(name, jax.random.PRNGKey(5), batch, 3).shape == batch.shape


@pytest.mark.parametrize(
    "name, fft", [("speckle_noise", False), ("defocus_blur", False), ("defocus_blur", True), ("spatter", False)]
)
def test_chunked_batches_equal_the_whole_batch(name, fft, image, monkeypatch):
    # large batches go through lax.map in chunks; here 2 frames a chunk, so 5 frames
    # make two chunks and a remainder, with leading axes (5,) and (1, 5); on the FFT
    # path the defocus blur takes two chunks a pass: one pass of 4 frames, then 1
    if fft:
        monkeypatch.setattr(filters, "SHIFT_ADD_TAPS", 0)
    assert C.streams_per_pass(name, image.shape, 2) == (2 if fft else 1)
    frames = jnp.stack([image, image[::-1], image[:, ::-1], 255 - image, image // 2])
    assert C.frames_per_pass(image.shape, len(frames)) is None  # one vmap by default
    whole = np.asarray(C.corrupt(name, jax.random.PRNGKey(2), frames, 2))
    frame_bytes = 4 * image.size
    monkeypatch.setattr(C, "WHOLE_BATCH_BYTES", 4 * frame_bytes)
    monkeypatch.setattr(C, "PASS_BYTES", 2 * frame_bytes)
    assert C.frames_per_pass(image.shape, 4) is None and C.frames_per_pass(image.shape, 5) == 2
    # the same draws; XLA may round a fused sum differently in the two programs, which
    # can move a deterministic blur's output across a grey level (seen: 0.1% of pixels)
    tol = 1 if name == "defocus_blur" else 0
    for got in (
        C.corrupt(name, jax.random.PRNGKey(2), frames, 2),
        C.corrupt(name, jax.random.PRNGKey(2), frames[None], 2)[0],
    ):
        diff = np.abs(np.asarray(got, int) - whole)
        assert diff.max() <= tol and (diff > 0).mean() < 0.01
    assert len({f.tobytes() for f in whole}) == len(frames)  # each frame its own key


def test_bad_names_and_severities_are_refused(image):
    with pytest.raises(ValueError, match="corruption must be one of"):
        C.corrupt("fog", jax.random.PRNGKey(0), image)
    with pytest.raises(ValueError, match="lower_fov is a renderer setting"):
        C.corrupt("lower_fov", jax.random.PRNGKey(0), image)
    for bad in (0, 6, 2.5):
        with pytest.raises(ValueError, match="severity must be an integer in 1..5"):
            C.corrupt("spatter", jax.random.PRNGKey(0), image, bad)
    assert C.env_overrides("lower_fov") == {"hfov_deg": 39.5}


def test_wrapper_corrupts_rgb_only_with_a_fresh_key_per_frame(objectnav):
    plain = wrappers.PoolAutoReset(objectnav, objectnav.pool)
    env = wrappers.Corrupt(plain, "speckle_noise", 5)
    key = jax.random.PRNGKey(0)
    s_c, s_p = jax.jit(env.reset)(key), jax.jit(plain.reset)(jax.random.split(key, 3)[0])  # same episode
    step_c, step_p = jax.jit(env.step), jax.jit(plain.step)  # one compile each, not op-by-op steps
    noises = []
    for action in (None, 1, 1):
        if action is not None:
            s_c, s_p = step_c(s_c, jnp.int32(action)), step_p(s_p, jnp.int32(action))
        assert np.array_equal(np.asarray(s_c.obs["depth"]), np.asarray(s_p.obs["depth"]))
        noise = np.asarray(s_c.obs["rgb"], int) - np.asarray(s_p.obs["rgb"], int)
        assert np.abs(noise).mean() > 5
        noises.append(noise)
    assert not np.array_equal(noises[1], noises[2])
    with pytest.raises(ValueError, match="corruption must be one of"):
        wrappers.Corrupt(plain, "fog")
