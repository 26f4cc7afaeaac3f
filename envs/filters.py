"""2-D filtering for the blur corruptions: kernels built at camera resolution and
resampled onto observation pixels, and per-channel correlation of (H, W, C) images by a
sum of shifted copies (small kernels) or row FFTs (large ones), padded by one gather.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def resample_kernel(k: np.ndarray, sy: float, sx: float) -> np.ndarray:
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


def conv2d(x: jax.Array, k: np.ndarray, mode: str) -> jax.Array:
    """Per-channel 2-D correlation of x (H, W, C) with kernel k, padded by `mode`.

    Small kernels as a sum of shifted copies (one fused loop; XLA's CPU depthwise
    convolution is several times slower); large ones by `conv2d_rows_fft`."""
    if takes_fft(k):
        return conv2d_rows_fft(x, k, mode)
    ry, rx = k.shape[0] // 2, k.shape[1] // 2
    h, w = x.shape[:2]
    xp = padded(x, ry, rx, mode)
    out = jnp.zeros_like(x)
    for (i, j), v in np.ndenumerate(k):
        if v != 0:
            out = out + float(v) * xp[i : i + h, j : j + w]
    return out


def conv2d_rows_fft(x: jax.Array, k: np.ndarray, mode: str) -> jax.Array:
    """`conv2d` for large kernels: a 1-D FFT along each image row, the kernel's rows as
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
    n = fft_size(w + 2 * rx)  # columns past w + 2 rx take the wrap-around, never read
    half = (h + 1) // 2  # output rows of each half; they share the middle row when h is odd
    # padding as one gather straight to the transform's length: a pad, then the FFT's
    # own zero padding to n, cost as much again as the whole forward transform
    rows = pad_index(h, ry, h + 2 * ry, mode)
    cols = pad_index(w, rx, n, mode)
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


def padded(x: jax.Array, ry: int, rx: int, mode: str) -> jax.Array:
    """x (H, W, C) padded by ry rows and rx columns each side, by `mode` (see
    `pad_index`), as one gather computed once into memory.

    jnp.pad's reflect and edge modes build the result from several reversed and
    broadcast slices, one pass each (at 56x56 they cost 7x the shifted-window sum they
    fed); a bare gather would be fused into, and recomputed by, every window that reads
    it. The sum with a stacked zero keeps it (XLA does not fuse a reduction into its
    consumers) and returns it exactly: defocus at 56x56 went 3x faster.
    """
    h, w = x.shape[:2]
    g = x[pad_index(h, ry, h + 2 * ry, mode)][:, pad_index(w, rx, w + 2 * rx, mode)]
    return jnp.sum(jnp.stack([g, jnp.zeros_like(g)]), axis=0)


def pad_index(size: int, r: int, length: int, mode: str) -> np.ndarray:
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


def fft_size(n: int) -> int:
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


SHIFT_ADD_TAPS = 49


def takes_fft(k: np.ndarray) -> bool:
    """Whether `conv2d` convolves with kernel k by `conv2d_rows_fft`."""
    return np.count_nonzero(k) > SHIFT_ADD_TAPS


def gaussian_blur(x: jax.Array, sy: float, sx: float) -> jax.Array:
    """Separable Gaussian blur of (H, W, C), edges replicated (skimage's 'nearest')."""
    out = conv2d(x, gaussian_kernel_1d(sy)[:, None], "edge")
    return conv2d(out, gaussian_kernel_1d(sx)[None, :], "edge")
