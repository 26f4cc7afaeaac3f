"""RobustNav's visual corruptions (after ImageNet-C), as pure jittable functions.

    out = corrupt("defocus_blur", key, rgb, severity=5)   # (..., H, W, 3) uint8 -> uint8

`name` and `severity` (1..5) are static; `key` draws the random parts anew for every
frame (leading axes are vmapped). `camera_crack` also takes `scene_id`: its crack is
fixed per scene. Lower FOV is no image operation: `env_overrides("lower_fov")` gives the
renderer setting (hfov 39.5 degrees).

Resolution. The original corrupts the 400x300 camera frame and then resizes it to the
network's input. We corrupt the observation itself, with every spatial constant mapped
from camera pixels to observation pixels (horizontal scale W/400, vertical H/300, since
the 4:3 frame is squeezed): blur kernels are built at camera resolution and integrated
over each observation pixel's footprint, so a defocus disk or a motion streak covers the
same fraction of the view at 56x56 as at 400x300; spatter's noise field is drawn at the
observation's resolution and blurred with the scaled sigma, its amplitude set so that
the blurred field has the original's mean and standard deviation (thresholding it then
covers the same fraction of the view); per-pixel speckle and lighting are unchanged.
Rendering at 400x300 and resizing would cost ~40x the pixels of a 56x56 observation
inside every training and evaluation step; mapping the constants costs nothing and
keeps each corruption's footprint, which is what the robustness numbers depend on.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from scipy.special import ndtri

NAMES = ("speckle_noise", "defocus_blur", "motion_blur", "low_lighting", "spatter", "camera_crack")
ALL = NAMES + ("lower_fov",)  # the seven of the paper; lower_fov is a renderer setting
SEVERITIES = (1, 2, 3, 4, 5)
CAMERA_W, CAMERA_H = 400, 300  # the original frame the constants refer to
LOWER_FOV_DEG = 39.5
# Bump when what a corruption computes changes (a kernel, a constant, a distribution;
# not its speed, nor which random draws a key gives): evaluations store it, and the
# studies evaluate a run again when its stored version differs. 2: defocus kernels
# resampled by footprint overlap. 3: defocus kernels keep the original's mass (not
# renormalised: 1.013 and 1.011 at severities 4 and 5, see `defocus_kernel`).
VERSION = 3

# Batches of up to WHOLE_BATCH_BYTES of float frames are corrupted in one pass; larger
# ones in chunks of PASS_BYTES (see frames_per_pass): 4 frames at 224x224, 69 at 56x56,
# one chunk a pass, or two for the FFT-path defocus blur (see streams_per_pass).
WHOLE_BATCH_BYTES = 16 << 20
PASS_BYTES = 5 << 19

# docs/protocol.md, per severity 1..5
SPECKLE_C = (0.15, 0.2, 0.35, 0.45, 0.6)
DEFOCUS = ((3, 0.1), (4, 0.5), (6, 0.5), (8, 0.5), (10, 0.5))  # (radius, alias sigma)
MOTION = ((10, 3), (15, 5), (15, 8), (15, 12), (20, 15))  # (radius, sigma)
LOW_LIGHT_C = (0.1, 0.2, 0.3, 0.4, 0.5)
SPATTER = (
    (0.65, 0.3, 4, 0.69, 0.6, 0),
    (0.65, 0.3, 3, 0.68, 0.6, 0),
    (0.65, 0.3, 2, 0.68, 0.5, 0),
    (0.65, 0.3, 1, 0.65, 1.5, 1),
    (0.67, 0.4, 1, 0.65, 1.5, 1),
)  # loc, scale, sigma, thr, s2, mud
WATER_RGB = (175 / 255, 238 / 255, 238 / 255)
MUD_RGB = (63 / 255, 42 / 255, 20 / 255)


def check(name: str, severity: int) -> None:
    if name not in NAMES:
        hint = " (lower_fov is a renderer setting: see env_overrides)" if name == "lower_fov" else ""
        raise ValueError(f"corruption must be one of {NAMES}, got {name!r}{hint}")
    if severity not in SEVERITIES:
        raise ValueError(f"severity must be an integer in 1..5, got {severity!r}")


def env_overrides(name: str) -> dict:
    """Renderer overrides of a corruption: {'hfov_deg': 39.5} for lower_fov, else {}."""
    if name not in ALL:
        raise ValueError(f"corruption must be one of {ALL}, got {name!r}")
    return {"hfov_deg": LOWER_FOV_DEG} if name == "lower_fov" else {}


def corrupt(name: str, key: jax.Array, rgb: jax.Array, severity: int = 5, scene_id: jax.Array | int = 0) -> jax.Array:
    """Applies corruption `name` at `severity` to uint8 images (..., H, W, 3)."""
    check(name, severity)
    lead = rgb.shape[:-3]
    flat = rgb.reshape((-1,) + rgb.shape[-3:])
    keys = jax.random.split(key, flat.shape[0])
    ids = jnp.broadcast_to(jnp.asarray(scene_id, jnp.int32), lead).reshape(-1)
    fn = _FUNCS[name]
    one = lambda a: _to_uint8(fn(a[0], a[1].astype(jnp.float32) / 255.0, severity, a[2]))
    chunk = frames_per_pass(rgb.shape[-3:], flat.shape[0])
    if chunk is None or chunk >= flat.shape[0]:
        out = jax.vmap(one)((keys, flat, ids))
    else:
        out = _in_passes(one, (keys, flat, ids), chunk, streams_per_pass(name, rgb.shape[-3:], severity))
    return out.reshape(rgb.shape)


def streams_per_pass(name: str, frame_shape: tuple[int, int, int], severity: int) -> int:
    """How many independent chunks a pass of `corrupt` holds: 2 for the defocus blur
    where its kernel takes the FFT path (XLA's CPU FFT runs on one thread; two
    independent chunks let XLA run two transforms at once, one a core: 224x224,
    batch 256, 1.2-1.3x faster, alternated), else 1 (XLA already splits the other
    loops over the cores; two chunks made speckle and spatter 2x slower)."""
    if name != "defocus_blur":
        return 1
    return 2 if _takes_fft(_defocus_taps(*frame_shape[:2], severity)) else 1


def _in_passes(fn, xs, chunk: int, streams: int):
    """vmap(fn) over the leading axis of the pytree xs, in lax.map passes of `streams`
    independent vmaps of `chunk` items each (the remainder in passes of one)."""
    n = jax.tree.leaves(xs)[0].shape[0]
    per = chunk * streams
    full = n // per
    if streams == 1 or full == 0:
        return jax.lax.map(fn, xs, batch_size=chunk)

    def one_pass(a):
        return jnp.concatenate(
            [jax.vmap(fn)(jax.tree.map(lambda x: x[i * chunk : (i + 1) * chunk], a)) for i in range(streams)]
        )

    head = jax.lax.map(one_pass, jax.tree.map(lambda x: x[: full * per].reshape((full, per) + x.shape[1:]), xs))
    head = head.reshape((full * per,) + head.shape[2:])
    if full * per == n:
        return head
    rest = jax.lax.map(fn, jax.tree.map(lambda x: x[full * per :], xs), batch_size=chunk)
    return jnp.concatenate([head, rest])


def frames_per_pass(frame_shape: tuple[int, int, int], frames: int) -> int | None:
    """How many of `frames` frames of `frame_shape` `corrupt` processes together: all of
    them (None) while their float copies fit in `WHOLE_BATCH_BYTES`, else chunks of about
    `PASS_BYTES` (lax.map over vmapped chunks). A corruption's stages each read what the
    last one wrote; a batch of 256 224x224 frames (154 MB as floats) streams each stage
    through memory, a chunk of 4 stays in cache (224x224, batch 256: speckle 2x faster,
    defocus 1.25x, spatter and low light 1.2-1.3x, motion blur and crack unchanged;
    56x56, batch 1024: speckle, defocus and motion blur 1.7-2x). Small batches are
    faster in one pass (56x56, batch 256: chunks of 69 made defocus and motion blur
    1.5-2x slower). Each frame keeps its key, so the draws are the same either way;
    XLA may round a fused sum differently in the two programs (tested)."""
    nbytes = 4 * int(np.prod(frame_shape))
    if frames * nbytes <= WHOLE_BATCH_BYTES:
        return None
    return max(1, PASS_BYTES // nbytes)


def _to_uint8(x):
    return (jnp.clip(x, 0.0, 1.0) * 255.0).astype(jnp.uint8)  # truncation, like the original


def _scales(h: int, w: int) -> tuple[float, float]:
    return h / CAMERA_H, w / CAMERA_W


# --- kernels built at camera resolution, integrated onto observation pixels ------------


def _resample_kernel(k: np.ndarray, sy: float, sx: float) -> np.ndarray:
    """A kernel on camera pixels -> the same kernel on observation pixels: each camera
    pixel's weight is shared among the observation pixels its footprint overlaps, in
    proportion to the overlap (a box-filter resampling), so that no observation pixel
    gathers one camera pixel and its neighbour two (a nearest-pixel sum leaves such
    notches in a disk when the scale is not an integer). Each camera pixel's overlaps
    add up to 1, so the kernel's sum is kept (not renormalised)."""
    return _footprints(k.shape[0], sy) @ k @ _footprints(k.shape[1], sx).T


def _footprints(n: int, scale: float) -> np.ndarray:
    """(m, n): the fraction of camera pixel j (of n, centred on 0) that falls in
    observation pixel i (of m, centred on 0) when camera pixels are `scale` wide."""
    c = (n - 1) / 2
    lo, hi = (np.arange(n) - c - 0.5) * scale, (np.arange(n) - c + 0.5) * scale
    r = int(np.ceil(hi[-1] - 0.5))  # the outermost observation pixel the kernel reaches
    centres = np.arange(-r, r + 1)[:, None]
    overlap = np.clip(np.minimum(hi, centres + 0.5) - np.maximum(lo, centres - 0.5), 0.0, None)
    return overlap / scale


def gaussian_kernel_1d(sigma: float, truncate: float = 4.0) -> np.ndarray:
    r = max(int(truncate * sigma + 0.5), 0)
    x = np.arange(-r, r + 1)
    g = np.exp(-0.5 * (x / max(sigma, 1e-6)) ** 2)
    return g / g.sum()


def defocus_kernel(radius: float, alias: float) -> np.ndarray:
    """The disk of ImageNet-C's defocus blur, at camera resolution, as the original
    builds it: the aliased disk on a 17x17 grid (radius <= 8; 2 radius + 1 wide above)
    normalised to sum 1, then OpenCV's Gaussian blur of it (ksize 3, or 5 above radius
    8; sigma `alias`; OpenCV's default border, reflect-101), not renormalised. Where the
    disk reaches the grid's edge (radius 8 and 10, severities 4 and 5) the reflected
    border adds mass: the kernel sums to 1.0130 and 1.0108 there, so the original
    brightens the image by about 1%; severities 1-3 sum to 1."""
    half = 8 if radius <= 8 else int(radius)
    ksize = 3 if radius <= 8 else 5
    lin = np.arange(-half, half + 1)
    xx, yy = np.meshgrid(lin, lin)
    disk = (xx**2 + yy**2 <= radius**2).astype(np.float64)
    disk /= disk.sum()
    # Gaussian anti-aliasing of the disk, a ksize x ksize kernel of sigma `alias`
    g = np.exp(-0.5 * (np.arange(ksize) - ksize // 2) ** 2 / alias**2)
    g /= g.sum()
    padded = np.pad(disk, ksize // 2, mode="reflect")  # numpy's reflect is reflect-101
    smooth = np.zeros_like(disk)
    for i in range(ksize):
        for j in range(ksize):
            smooth += g[i] * g[j] * padded[i : i + disk.shape[0], j : j + disk.shape[1]]
    return smooth


def _conv2d(x: jax.Array, k: np.ndarray, mode: str) -> jax.Array:
    """Per-channel 2-D correlation of x (H, W, C) with kernel k, padded by `mode`.

    Small kernels as a sum of shifted copies (one fused loop; XLA's CPU depthwise
    convolution is several times slower); large ones by `_conv2d_rows_fft`."""
    if _takes_fft(k):
        return _conv2d_rows_fft(x, k, mode)
    ry, rx = k.shape[0] // 2, k.shape[1] // 2
    h, w = x.shape[:2]
    xp = _padded(x, ry, rx, mode)
    out = jnp.zeros_like(x)
    for (i, j), v in np.ndenumerate(k):
        if v != 0:
            out = out + float(v) * xp[i : i + h, j : j + w]
    return out


def _conv2d_rows_fft(x: jax.Array, k: np.ndarray, mode: str) -> jax.Array:
    """`_conv2d` for large kernels: a 1-D FFT along each image row, the kernel's rows as
    taps down the columns in that domain, and the inverse FFT.

    Cheaper here than a 2-D FFT of the padded image (two 1-D transforms of the rows
    instead of four). The image's top and bottom halves (each with the rows its outputs
    read) travel as the real and imaginary parts of one complex image: the kernel is
    real, so the correlation of a + ib is that of a plus i times that of b, and one
    complex transform of n points does the work of two real ones without the real
    transforms' packing passes (defocus at 224x224: 1.26-1.34x faster than rfft/irfft).
    The kh taps cost a multiply-add per frequency each, half as many when the kernel is
    symmetric top to bottom (rows i and kh-1-i share a spectrum, so their inputs are
    added first), and real ones when it is symmetric left to right (each row is centred
    on column 0 of the transform, so its spectrum is real; the defocus disks are
    symmetric both ways)."""
    kh, kw = k.shape
    ry, rx = kh // 2, kw // 2
    h, w = x.shape[:2]
    n = _fft_size(w + 2 * rx)  # columns past w + 2 rx take the wrap-around, never read
    half = (h + 1) // 2  # output rows of each half; they share the middle row when h is odd
    # padding as one gather straight to the transform's length: a pad, then the FFT's
    # own zero padding to n, cost as much again as the whole forward transform
    rows = _pad_index(h, ry, h + 2 * ry, mode)
    cols = _pad_index(w, rx, n, mode)
    lines = jnp.swapaxes(x, 1, 2)  # (H, C, W): each image row's channels as lines
    top, bottom = rows[: half + 2 * ry], rows[h - half :]
    z = jax.lax.complex(lines[top][..., cols], lines[bottom][..., cols])  # (half + 2 ry, C, n)
    # correlation with row k[i] = circular convolution with its mirror image, centred
    # on column 0 (so a symmetric row has a real spectrum); the output then starts at rx
    taps = np.zeros((kh, n))
    taps[:, : rx + 1] = k[:, rx::-1]
    taps[:, n - (kw - 1 - rx) :] = k[:, kw - 1 : rx : -1]
    spec = np.fft.fft(taps, axis=-1)
    real = np.allclose(spec.imag, 0.0, atol=1e-12)
    spec = spec.real.astype(np.float32) if real else spec.astype(np.complex64)
    f = jnp.fft.fft(z, axis=-1)
    folded = np.array_equal(k, k[::-1])
    out = 0.0
    for i in range(ry + 1 if folded else kh):
        a = f[i : i + half]
        j = kh - 1 - i
        if folded and j != i:
            a = a + f[j : j + half]
        out = out + spec[i] * a
    both = jnp.fft.ifft(out, axis=-1)[..., rx : rx + w]  # (half, C, w)
    full = jnp.concatenate([jnp.real(both), jnp.imag(both)[2 * half - h :]], axis=0)
    return jnp.swapaxes(full, 1, 2)


def _padded(x: jax.Array, ry: int, rx: int, mode: str) -> jax.Array:
    """x (H, W, C) padded by ry rows and rx columns each side, by `mode` (see
    `_pad_index`), as one gather computed once into memory.

    jnp.pad's reflect and edge modes build the result from several reversed and
    broadcast slices, one pass each (at 56x56 they cost 7x the shifted-window sum they
    fed); a bare gather would be fused into, and recomputed by, every window that reads
    it. The sum with a stacked zero keeps it (XLA does not fuse a reduction into its
    consumers) and returns it exactly: defocus at 56x56 went 3x faster.
    """
    h, w = x.shape[:2]
    g = x[_pad_index(h, ry, h + 2 * ry, mode)][:, _pad_index(w, rx, w + 2 * rx, mode)]
    return jnp.sum(jnp.stack([g, jnp.zeros_like(g)]), axis=0)


def _pad_index(size: int, r: int, length: int, mode: str) -> np.ndarray:
    """Source indices of an axis of `size` padded by r before, to `length` in all, as
    jnp.pad's "reflect" (mirror, edge not repeated) or "edge" mode would fill it."""
    i = np.arange(length) - r
    if mode == "reflect":
        period = 2 * (size - 1)
        i = np.abs((i + period) % period)
        i = np.where(i >= size, period - i, i)
    elif mode != "edge":
        raise ValueError(f"mode must be 'reflect' or 'edge', got {mode!r}")
    return np.clip(i, 0, size - 1)


def _fft_size(n: int) -> int:
    """The smallest m >= n whose prime factors are 2, 3 and 5 (fast FFT lengths)."""
    m = n
    while True:
        r = m
        for p in (2, 3, 5):
            while r % p == 0:
                r //= p
        if r == 1:
            return m
        m += 1


_SHIFT_ADD_TAPS = 49


def _takes_fft(k: np.ndarray) -> bool:
    """Whether `_conv2d` convolves with kernel k by `_conv2d_rows_fft`."""
    return np.count_nonzero(k) > _SHIFT_ADD_TAPS


def _gaussian_blur(x: jax.Array, sy: float, sx: float) -> jax.Array:
    """Separable Gaussian blur of (H, W, C), edges replicated (skimage's 'nearest')."""
    out = _conv2d(x, gaussian_kernel_1d(sy)[:, None], "edge")
    return _conv2d(out, gaussian_kernel_1d(sx)[None, :], "edge")


# --- the corruptions: (key, x float (H, W, 3) in [0, 1], severity, scene_id) -> float ---

_NORMAL_QUANTILES = ndtri((np.arange(65536) + 0.5) / 65536).astype(np.float32)


def _mix32(x: jax.Array) -> jax.Array:
    """A bijective 32-bit integer hash with strong avalanche (xor-shift-multiply, the
    "lowbias32" constants)."""
    x = (x ^ (x >> 16)) * jnp.uint32(0x7FEB352D)
    x = (x ^ (x >> 15)) * jnp.uint32(0x846CA68B)
    return x ^ (x >> 16)


def counter_bits(key, n: int) -> jax.Array:
    """n pseudo-random uint32 words: a Weyl sequence offset by one word of the key,
    hashed, xored with a second word, hashed again (a counter-based generator like
    threefry, about ten times cheaper per word on XLA's CPU, where threefry's 20 rounds
    were most of the noise corruptions' cost). Two 32-bit key words: frames never share
    a stream, even shifted."""
    a, b = jax.random.bits(key, (2,), jnp.uint32)
    return _mix32(_mix32(jax.lax.iota(jnp.uint32, n) * jnp.uint32(0x9E3779B9) + a) ^ b)


def fast_normal(key, shape) -> jax.Array:
    """Standard normals by inverse CDF from 16-bit uniforms: one 32-bit random word
    (`counter_bits`) per two values and a table lookup (the 65536 normal quantiles), no
    transcendental per value. Exact up to the 16-bit grid; tails end at 4.3 sigma, beyond
    what any corruption can show after clipping."""
    n = int(np.prod(shape))
    bits = counter_bits(key, (n + 1) // 2)
    table = jnp.asarray(_NORMAL_QUANTILES)
    z = jnp.concatenate([table[bits >> 16], table[bits & 0xFFFF]])
    return z[:n].reshape(shape)


def _speckle(key, x, severity, _):
    return x + x * SPECKLE_C[severity - 1] * fast_normal(key, x.shape)


def _defocus_taps(h: int, w: int, severity: int) -> np.ndarray:
    """The defocus kernel on the pixels of an h x w observation."""
    return _resample_kernel(defocus_kernel(*DEFOCUS[severity - 1]), *_scales(h, w))


def _defocus(key, x, severity, _):
    return _conv2d(x, _defocus_taps(*x.shape[:2], severity), "reflect")


def motion_taps(radius: int, sigma: float, scale: float) -> np.ndarray:
    """Weights of a one-sided Gaussian line kernel (2 radius + 1 camera pixels),
    summed onto observation-pixel steps along the line."""
    i = np.arange(2 * radius + 1)
    w = np.exp(-(i**2) / (2 * sigma**2))
    w /= w.sum()
    steps = np.round(i * scale).astype(int)
    taps = np.zeros(steps.max() + 1)
    np.add.at(taps, steps, w)
    return taps


def motion_angle(key) -> jax.Array:
    """The frame's blur direction in degrees, uniform in [-45, 45]."""
    return jax.random.uniform(key, (), minval=-45.0, maxval=45.0)


def motion_blur_at(x: jax.Array, taps: np.ndarray, angle_deg: jax.Array) -> jax.Array:
    """out(p) = sum_k taps[k] x(p - round(k (cos a, sin a))), edges replicated; the
    angle is measured in the image plane, x to the right and y up. Each tap is one
    shifted window of the edge-padded image (a dynamic slice, not a per-pixel gather)."""
    h, w, c = x.shape
    m = len(taps) - 1
    padded = jnp.pad(x, ((m, m), (m, m), (0, 0)), mode="edge")
    a = jnp.deg2rad(angle_deg)
    out = jnp.zeros_like(x)
    for k, wk in enumerate(taps):
        if wk == 0:
            continue
        dx = jnp.round(k * jnp.cos(a)).astype(jnp.int32)
        dy = jnp.round(k * jnp.sin(a)).astype(jnp.int32)  # rows grow downward: +dy reads below
        out = out + wk * jax.lax.dynamic_slice(padded, (m + dy, m - dx, 0), (h, w, c))
    return out


def _motion(key, x, severity, _):
    radius, sigma = MOTION[severity - 1]
    _, sx = _scales(*x.shape[:2])
    return motion_blur_at(x, motion_taps(radius, sigma, sx), motion_angle(key))


def low_light(x: jax.Array, c: float) -> jax.Array:
    """HSV value lowered by c, hue and saturation kept: RGB scales by (V - c) / V."""
    v = jnp.max(x, axis=-1, keepdims=True)
    return x * jnp.where(v > 0, jnp.clip(v - c, 0.0, 1.0) / jnp.maximum(v, 1e-12), 0.0)


def _low_light(key, x, severity, _):
    return low_light(x, LOW_LIGHT_C[severity - 1])


def liquid_layer(key, h: int, w: int, loc: float, scale: float, sigma: float) -> jax.Array:
    """Spatter's blurred Gaussian layer, with the statistics it has at camera resolution.

    At 400x300, N(loc, scale) blurred by sigma has standard deviation
    scale * ||g_sigma||_2; we draw at (h, w), blur by the scaled sigmas and rescale to
    that standard deviation, so a threshold covers the same fraction of the view."""
    sy, sx = _scales(h, w)
    z = _gaussian_blur(fast_normal(key, (h, w, 1)), sigma * sy, sigma * sx)
    target = scale * blurred_std(sigma, sigma)  # what the original's field has
    return loc + z[..., 0] * (target / blurred_std(sigma * sy, sigma * sx))


def blurred_std(sy: float, sx: float) -> float:
    """Standard deviation of unit white noise after a separable Gaussian blur."""
    g_y, g_x = gaussian_kernel_1d(sy), gaussian_kernel_1d(sx)
    return float(np.sqrt(np.sum(g_y**2) * np.sum(g_x**2)))


def spatter_from_layer(x: jax.Array, layer: jax.Array, severity: int) -> jax.Array:
    """Spatter given its liquid layer (H, W): mud for severities 4-5, water for 1-3."""
    _, _, _, thr, s2, mud = SPATTER[severity - 1]
    sy, sx = _scales(*x.shape[:2])
    layer = jnp.where(layer < thr, 0.0, layer)
    if mud:
        m = _gaussian_blur((layer > thr).astype(jnp.float32)[..., None], s2 * sy, s2 * sx)[..., 0]
        m = jnp.where(m < 0.8, 0.0, m)[..., None]
        return x * (1 - m) + m * jnp.asarray(MUD_RGB)
    # Water: drop edges catch the light. The original's Canny edges, distance transform,
    # histogram equalisation and emboss become: distance-like ramp from each drop's
    # boundary (a blurred inside mask), embossed, positive part, normalised.
    inside = (layer > 0).astype(jnp.float32)[..., None]
    ramp = _gaussian_blur(inside, max(2 * sy, 0.5), max(2 * sx, 0.5))
    emboss = np.array([[-2, -1, 0], [-1, 1, 1], [0, 1, 2]], np.float64)
    lit = jnp.maximum(_conv2d(ramp, emboss, "edge"), 0.0)
    lit = _conv2d(lit, np.full((3, 3), 1 / 9), "edge")
    m = layer[..., None] * lit
    m = m / jnp.maximum(jnp.max(m), 1e-6) * s2
    return x + m * jnp.asarray(WATER_RGB)


def _spatter(key, x, severity, _):
    loc, scale, sigma = SPATTER[severity - 1][:3]
    return spatter_from_layer(x, liquid_layer(key, x.shape[0], x.shape[1], loc, scale, sigma), severity)


# --- camera crack: procedural branching fractures, fixed per scene ----------------------

CRACK_ARMS, CRACK_SEGMENTS, CRACK_BRANCHES, BRANCH_SEGMENTS = 7, 8, 2, 4
ARM_STEP, BRANCH_STEP = 0.09, 0.05  # mean segment lengths, as fractions of the image


def crack_segments(scene_id, size: float = 1.0) -> jax.Array:
    """Segments (M, 2, 2) of a scene's crack, in image-fraction coordinates (x, y).

    Arms radiate from an impact point as jittered random walks, each with side
    branches; position, scale and rotation are drawn from the scene's key; `size`
    scales the whole pattern (severity 5 is the full crack)."""
    key = jax.random.fold_in(jax.random.PRNGKey(0x5EED), scene_id)
    k_pos, k_scale, k_rot, k_arm, k_br = jax.random.split(key, 5)
    centre = jax.random.uniform(k_pos, (2,), minval=0.2, maxval=0.8)
    scale = size * jax.random.uniform(k_scale, (), minval=0.5, maxval=1.0)
    rot = jax.random.uniform(k_rot, (), maxval=2 * jnp.pi)

    def walk(key, start, angle, n, step):
        k_len, k_turn = jax.random.split(key)
        lengths = step * jax.random.uniform(k_len, (n,), minval=0.5, maxval=1.5)
        turns = jnp.cumsum(jax.random.uniform(k_turn, (n,), minval=-0.35, maxval=0.35))
        d = jnp.stack([jnp.cos(angle + turns), jnp.sin(angle + turns)], -1) * lengths[:, None]
        pts = start + jnp.concatenate([jnp.zeros((1, 2)), jnp.cumsum(d, 0)])
        return jnp.stack([pts[:-1], pts[1:]], 1)  # (n, 2, 2)

    arm_angles = rot + 2 * jnp.pi * jnp.arange(CRACK_ARMS) / CRACK_ARMS
    arm_keys = jax.random.split(k_arm, CRACK_ARMS)
    arms = jax.vmap(lambda k, a: walk(k, centre, a, CRACK_SEGMENTS, ARM_STEP * scale))(arm_keys, arm_angles)
    k_node, k_side, k_walk = jax.random.split(k_br, 3)
    nodes = jax.random.randint(k_node, (CRACK_ARMS, CRACK_BRANCHES), 1, CRACK_SEGMENTS)
    sides = jnp.where(jax.random.bernoulli(k_side, 0.5, (CRACK_ARMS, CRACK_BRANCHES)), 1.0, -1.0)
    starts = jnp.take_along_axis(arms[:, :, 0], nodes[..., None], 1)  # (A, B, 2)
    angles = arm_angles[:, None] + sides * 0.7
    br_keys = jax.random.split(k_walk, CRACK_ARMS * CRACK_BRANCHES).reshape(CRACK_ARMS, CRACK_BRANCHES, -1)
    branches = jax.vmap(jax.vmap(lambda k, s, a: walk(k, s, a, BRANCH_SEGMENTS, BRANCH_STEP * scale)))(
        br_keys, starts, angles
    )
    return jnp.concatenate([arms.reshape(-1, 2, 2), branches.reshape(-1, 2, 2)])


def crack_mask(scene_id, h: int, w: int, size: float = 1.0) -> jax.Array:
    """(h, w) float in [0, 1]: 1 on the crack's lines (about 1.5 camera pixels wide)."""
    seg = crack_segments(scene_id, size)
    longest = 1.5 * ARM_STEP * max(h, w)  # the longest segment, in pixels
    n = int(math.ceil(2 * longest)) + 2  # samples every half pixel
    t = jnp.linspace(0.0, 1.0, n)
    pts = seg[:, None, 0] + t[None, :, None] * (seg[:, None, 1] - seg[:, None, 0])  # (M, n, 2)
    cols = jnp.round(pts[..., 0] * (w - 1)).astype(jnp.int32).reshape(-1)
    rows = jnp.round(pts[..., 1] * (h - 1)).astype(jnp.int32).reshape(-1)
    inside = (cols >= 0) & (cols < w) & (rows >= 0) & (rows < h)
    mask = jnp.zeros((h, w)).at[jnp.clip(rows, 0, h - 1), jnp.clip(cols, 0, w - 1)].max(inside.astype(jnp.float32))
    if max(h, w) >= 2 * CAMERA_H / 1.5:  # lines stay ~1.5 camera pixels wide when large
        mask = jax.lax.reduce_window(mask, 0.0, jax.lax.max, (3, 3), (1, 1), "SAME")
    return mask


def crack_size(severity: int) -> float:
    """RobustNav has one crack; severities 1..4 are smaller versions of it."""
    return 0.5 + 0.1 * severity


def _crack(key, x, severity, scene_id):
    h, w = x.shape[:2]
    line = crack_mask(scene_id, h, w, crack_size(severity))[..., None]
    glint = jnp.roll(line, (1, 1), (0, 1)) * (1 - line)  # a bright edge beside the dark core
    out = x * (1 - 0.8 * line)
    return out + glint * (1 - out) * 0.6


_FUNCS = {
    "speckle_noise": _speckle,
    "defocus_blur": _defocus,
    "motion_blur": _motion,
    "low_lighting": _low_light,
    "spatter": _spatter,
    "camera_crack": _crack,
}
