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

from envs import filters, noise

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
    return 2 if filters.takes_fft(_defocus_taps(*frame_shape[:2], severity)) else 1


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


# --- the corruptions: (key, x float (H, W, 3) in [0, 1], severity, scene_id) -> float ---


def _speckle(key, x, severity, _):
    return x + x * SPECKLE_C[severity - 1] * noise.fast_normal(key, x.shape)


def _defocus_taps(h: int, w: int, severity: int) -> np.ndarray:
    """The defocus kernel on the pixels of an h x w observation."""
    return filters.resample_kernel(filters.defocus_kernel(*DEFOCUS[severity - 1]), *_scales(h, w))


def _defocus(key, x, severity, _):
    return filters.conv2d(x, _defocus_taps(*x.shape[:2], severity), "reflect")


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
    z = filters.gaussian_blur(noise.fast_normal(key, (h, w, 1)), sigma * sy, sigma * sx)
    target = scale * blurred_std(sigma, sigma)  # what the original's field has
    return loc + z[..., 0] * (target / blurred_std(sigma * sy, sigma * sx))


def blurred_std(sy: float, sx: float) -> float:
    """Standard deviation of unit white noise after a separable Gaussian blur."""
    g_y, g_x = filters.gaussian_kernel_1d(sy), filters.gaussian_kernel_1d(sx)
    return float(np.sqrt(np.sum(g_y**2) * np.sum(g_x**2)))


def spatter_from_layer(x: jax.Array, layer: jax.Array, severity: int) -> jax.Array:
    """Spatter given its liquid layer (H, W): mud for severities 4-5, water for 1-3."""
    _, _, _, thr, s2, mud = SPATTER[severity - 1]
    sy, sx = _scales(*x.shape[:2])
    layer = jnp.where(layer < thr, 0.0, layer)
    if mud:
        m = filters.gaussian_blur((layer > thr).astype(jnp.float32)[..., None], s2 * sy, s2 * sx)[..., 0]
        m = jnp.where(m < 0.8, 0.0, m)[..., None]
        return x * (1 - m) + m * jnp.asarray(MUD_RGB)
    # Water: drop edges catch the light. The original's Canny edges, distance transform,
    # histogram equalisation and emboss become: distance-like ramp from each drop's
    # boundary (a blurred inside mask), embossed, positive part, normalised.
    inside = (layer > 0).astype(jnp.float32)[..., None]
    ramp = filters.gaussian_blur(inside, max(2 * sy, 0.5), max(2 * sx, 0.5))
    emboss = np.array([[-2, -1, 0], [-1, 1, 1], [0, 1, 2]], np.float64)
    lit = jnp.maximum(filters.conv2d(ramp, emboss, "edge"), 0.0)
    lit = filters.conv2d(lit, np.full((3, 3), 1 / 9), "edge")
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
