"""Image preprocessing: downsampling, normalisation, the global view and the attention windows.

* Downsampling (thesis section 2.6.6: images "rescaled ... with smoothing to reduce the effect
  of input noise"): block averaging over ``factor x factor`` pixels, optionally after a
  Gaussian pre-smoothing; the global view of section 4.4 is the raw 60 x 80 image averaged
  over 2 x 2 blocks to 30 x 40.
* Normalisation: zero mean and unit variance (section 3.5, "to take into account lighting
  changes between daytime and night time"), or zero mean and unit l2 norm (section 4.5,
  Fig. 4.5), or none.
* Attention windows (section 4.4): 30 x 40 sub-images of the raw image centred at (15, 22)
  (left) and (15, 55) (right).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from sklearn.base import BaseEstimator, TransformerMixin

GLOBAL_SHAPE = (30, 40)
WINDOW_SHAPE = (30, 40)
LEFT_CENTRE = (15, 22)
RIGHT_CENTRE = (15, 55)
NORMALISATIONS = ("zscore", "l2", "none")
# the dark level added before the log, in grey levels: near-black pixels' noise is not blown up
LOG_DARK = 8.0


def _as_stack(images) -> np.ndarray:
    a = np.asarray(images)
    if a.ndim == 2:
        a = a[None]
    if a.ndim == 4:  # colour: ITU-R 601 grey, as the frame grabber
        a = a[..., 0] * 0.299 + a[..., 1] * 0.587 + a[..., 2] * 0.114
    if a.ndim != 3:
        raise ValueError(
            f"expected images of shape (rows, cols) or (n, rows, cols[, 3]); "
            f"got {np.shape(images)}"
        )
    return a.astype(np.float32, copy=False)


def gaussian_smooth(images: np.ndarray, sigma: float) -> np.ndarray:
    """Separable Gaussian smoothing of a stack (n, rows, cols), edges replicated."""
    if sigma <= 0:
        return images
    r = max(1, int(np.ceil(3 * sigma)))
    x = np.arange(-r, r + 1, dtype=np.float32)
    k = np.exp(-0.5 * (x / sigma) ** 2)
    k /= k.sum()
    out = np.pad(images, ((0, 0), (r, r), (0, 0)), mode="edge")
    out = sum(k[i] * out[:, i : i + images.shape[1]] for i in range(2 * r + 1))
    out = np.pad(out, ((0, 0), (0, 0), (r, r)), mode="edge")
    out = sum(k[i] * out[:, :, i : i + images.shape[2]] for i in range(2 * r + 1))
    return out.astype(np.float32)


def block_average(images, factor: int = 2) -> np.ndarray:
    """Average over ``factor x factor`` blocks: (n, r, c) -> (n, r // f, c // f)."""
    a = _as_stack(images)
    n, r, c = a.shape
    r2, c2 = r // factor, c // factor
    a = a[:, : r2 * factor, : c2 * factor]
    return a.reshape(n, r2, factor, c2, factor).mean(axis=(2, 4), dtype=np.float32)


def downsample(images, factor: int = 2, smooth_sigma: float = 0.0) -> np.ndarray:
    """Smoothing (optional Gaussian of ``smooth_sigma`` pixels) then block averaging."""
    a = _as_stack(images)
    if smooth_sigma > 0:
        a = gaussian_smooth(a, smooth_sigma)
    return block_average(a, factor)


def global_view(images) -> np.ndarray:
    """The global view of section 4.4: 2 x 2 averaging of the raw 60 x 80 image to 30 x 40."""
    return block_average(images, 2)


def bearing_strip(images) -> np.ndarray:
    """Rows averaged in pairs, every column kept: (n, r, c) -> (n, r // 2, c).  The view that
    alignment compares (:func:`column_shift`): a change of heading moves an equidistant
    fish-eye's image sideways, by ``fov_deg / c`` degrees a column along its horizon."""
    a = _as_stack(images).astype(np.float32)
    r2 = a.shape[1] // 2
    return 0.5 * (a[:, 0 : 2 * r2 : 2] + a[:, 1 : 2 * r2 : 2])


def column_shift(a: np.ndarray, b: np.ndarray, max_shift: int) -> float:
    """The sideways shift ``k`` (in columns) at which column ``c + k`` of view ``a`` best shows
    what column ``c`` of view ``b`` shows, for ``|k| <= max_shift``: the mean squared difference
    of the overlapping columns, each overlap z-scored (so lighting's gain and offset do not
    count), least at ``k``; refined to a fraction of a column by the parabola through the best
    shift and its neighbours.  ``a`` and ``b`` are (rows, cols) views of one shape."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    if a.shape != b.shape or a.ndim != 2:
        raise ValueError(f"views of shapes {a.shape} and {b.shape}; expected one 2-d shape")
    w = a.shape[1]
    m = int(min(max(max_shift, 0), w - 2))
    cost = np.empty(2 * m + 1)
    for i, k in enumerate(range(-m, m + 1)):
        x, y = (a[:, k:], b[:, : w - k]) if k >= 0 else (a[:, : w + k], b[:, -k:])
        x = x - x.mean()
        y = y - y.mean()
        sx, sy = x.std(), y.std()
        cost[i] = ((x / sx - y / sy) ** 2).mean() if sx > 0 and sy > 0 else np.inf
    if not np.isfinite(cost).any():
        return 0.0
    j = int(np.argmin(cost))
    off = 0.0
    if 0 < j < 2 * m and np.isfinite(cost[j - 1 : j + 2]).all():
        c0, c1, c2 = cost[j - 1], cost[j], cost[j + 1]
        den = c0 - 2 * c1 + c2
        if den > 0:
            off = 0.5 * (c0 - c2) / den
    return float(j - m + off)


def gradient_magnitude(images) -> np.ndarray:
    """The magnitude of each image's intensity gradient, (n, r, c) -> (n, r, c): central
    differences inside, one-sided at the borders (``numpy.gradient``).  An edge view: a
    change of lighting scales it (which normalising undoes) but shifts nothing, and its
    strongest parts are the lines where walls meet the floor and the doors' sides."""
    a = _as_stack(images).astype(np.float32)
    gy, gx = np.gradient(a, axis=(1, 2))
    return np.hypot(gx, gy).astype(np.float32)


def log_intensity(images) -> np.ndarray:
    """The log of each pixel's intensity (plus :data:`LOG_DARK`), (n, r, c) -> (n, r, c).  A
    camera's gain becomes an offset and its gamma a scale, both of which the z-score of
    section 3.5 then takes out; a light's shading of a surface becomes an offset on it."""
    return np.log(np.maximum(_as_stack(images), 0.0) + LOG_DARK).astype(np.float32)


@lru_cache(maxsize=8)
def _polynomial_basis(shape: tuple[int, int], order: int = 2) -> np.ndarray:
    """An orthonormal basis of the polynomial surfaces of degree <= ``order`` over a view's
    pixels, (rows * cols, (order + 1) (order + 2) / 2): the monomials 1, x, y, x^2, xy, y^2, ...
    by degree, orthonormalised (computed once per shape and order; read-only)."""
    r, c = shape
    y, x = np.meshgrid(np.linspace(-1, 1, r), np.linspace(-1, 1, c), indexing="ij")
    monomials = [x**i * y ** (d - i) for d in range(order + 1) for i in range(d, -1, -1)]
    q = np.linalg.qr(np.stack([m.ravel() for m in monomials], 1))[0]
    q.flags.writeable = False
    return q


def log_minus_surface(images, order: int = 2) -> np.ndarray:
    """:func:`log_intensity` minus its least-squares polynomial surface of degree <= ``order``
    over the view, (n, r, c) -> (n, r, c)."""
    g = log_intensity(images)
    f = g.reshape(len(g), -1).astype(np.float64)
    q = _polynomial_basis(tuple(g.shape[1:]), int(order))
    return (f - (f @ q) @ q.T).reshape(g.shape).astype(np.float32)


def log_shading_removed(images) -> np.ndarray:
    """:func:`log_intensity` minus its least-squares quadratic surface over the view
    (:func:`log_minus_surface` of degree 2), (n, r, c) -> (n, r, c).  A light's direction
    shades the floor, each wall and the ceiling by a factor of its own, a field over the view
    that is smooth but for the surfaces' edges; in the log it is an added field, and its
    smooth part is what the quadratic fit takes away.  The edges, the texture and the
    layout's lines stay."""
    return log_minus_surface(images, 2)


# a view's filters before normalisation, by name (``input_filter``, ``window_filter``)
_VIEW_FILTERS = {
    "none": _as_stack,  # the intensities, as the thesis
    "gradient": gradient_magnitude,
    "log": log_intensity,
    "log-shading": log_shading_removed,
}
FILTERS = tuple(_VIEW_FILTERS)


def view_filter(images, how: str = "none") -> np.ndarray:
    """A view's filter before normalisation: ``none`` (the intensities, as the thesis),
    ``gradient`` (:func:`gradient_magnitude`), ``log`` (:func:`log_intensity`) or
    ``log-shading`` (:func:`log_shading_removed`)."""
    if how not in _VIEW_FILTERS:
        raise ValueError(f"input_filter {how!r}; expected one of {FILTERS}")
    return _VIEW_FILTERS[how](images)


def window(images, centre: tuple[int, int], shape: tuple[int, int] = WINDOW_SHAPE) -> np.ndarray:
    """A ``shape`` sub-image of each raw image, centred at ``centre`` = (row, col)."""
    a = _as_stack(images)
    h, w = shape
    r0, c0 = centre[0] - h // 2, centre[1] - w // 2
    if r0 < 0 or c0 < 0 or r0 + h > a.shape[1] or c0 + w > a.shape[2]:
        raise ValueError(
            f"window {shape} at {centre} does not fit in images of shape {a.shape[1:]}"
        )
    return a[:, r0 : r0 + h, c0 : c0 + w]


def attention_windows(images) -> tuple[np.ndarray, np.ndarray]:
    """The left and right attention windows of section 4.4 (30 x 40 each)."""
    return window(images, LEFT_CENTRE), window(images, RIGHT_CENTRE)


def normalise(vectors: np.ndarray, how: str = "zscore") -> np.ndarray:
    """Per-row normalisation of (n, d) vectors: zscore, l2 (zero mean, unit norm) or none."""
    if how not in NORMALISATIONS:
        raise ValueError(f"normalisation {how!r}; expected one of {NORMALISATIONS}")
    v = np.asarray(vectors, dtype=np.float32)
    if how == "none":
        return v
    v = v - v.mean(axis=1, keepdims=True)
    if how == "zscore":
        scale = v.std(axis=1, keepdims=True)
    else:
        scale = np.linalg.norm(v, axis=1, keepdims=True)
    return v / np.maximum(scale, 1e-8)


class Preprocessor(TransformerMixin, BaseEstimator):
    """Camera images to feature vectors (a stateless scikit-learn-style transformer).

    ``view``: ``global`` (2 x 2 averaging to 30 x 40), ``downsample`` (smoothing then
    ``factor x factor`` averaging), ``left`` / ``right`` (an attention window), ``attention``
    (both windows side by side) or ``raw``.
    """

    VIEWS = ("global", "downsample", "left", "right", "attention", "raw")

    def __init__(
        self,
        view: str = "global",
        normalize: str = "zscore",
        factor: int = 2,
        smooth_sigma: float = 0.0,
    ):
        self.view = view
        self.normalize = normalize
        self.factor = factor
        self.smooth_sigma = smooth_sigma

    def images(self, images) -> np.ndarray:
        """The view as images (n, rows, cols), before normalisation."""
        if self.view not in self.VIEWS:
            raise ValueError(f"view {self.view!r}; expected one of {self.VIEWS}")
        if self.view == "global":
            return (
                global_view(images)
                if self.smooth_sigma <= 0
                else downsample(images, 2, self.smooth_sigma)
            )
        if self.view == "downsample":
            return downsample(images, self.factor, self.smooth_sigma)
        if self.view == "left":
            return window(images, LEFT_CENTRE)
        if self.view == "right":
            return window(images, RIGHT_CENTRE)
        if self.view == "attention":
            left, right = attention_windows(images)
            return np.concatenate([left, right], axis=2)
        return _as_stack(images)

    def transform(self, images) -> np.ndarray:
        v = self.images(images)
        return normalise(v.reshape(len(v), -1), self.normalize)

    def fit(self, images=None, y=None) -> Preprocessor:
        return self
