r"""Images and masks of one cell -> its sub-pixel outline as a `Contour` (marching squares).

`contour_from_mask` outlines a binary mask at the 0.5 level; `contour_from_image` a grey-level
image at the level half-way between the cell and background intensities (`image_level`: Otsu's
classes, their medians). The iso-line is found by marching squares with linear interpolation
between pixel centres (`skimage.measure.find_contours`), and with the edge blur measured (the
default) each vertex is then moved to where the blurred-step model of the edge fits the pixels about
it best (`edge_locator`: no pixel locking); the largest closed object is kept
(smaller ones are ignored with a warning, one of at least half its area is refused as a second
cell), objects cut by the image border are refused, and so is one object that is cells touching
(a waist, `contour.touching_cells`). `read_image` loads `.npy`, `.npz` or image
files; `observation_from_image` goes on to the meridian. Pixel (row i, column j) has its centre at
(x, y) = (j, i) * pixel size; pixel sizes are read by `capjax.lengths.parse_length`.
"""

from __future__ import annotations

import dataclasses
import math
import os
import warnings

import numpy as np

from capjax.lengths import parse_length

from ..views import AbstractView, Silhouette, view_from_name
from . import edge_blur as _edge_blur
from .contour import Contour, signed_area, touching_cells
from .edge_locator import refine_outline
from .files import contour_from_arrays
from .meridian import Observation, meridian_from_contour

MAX_IMAGE_PIXELS = 2**26
# a second closed object at least this fraction of the largest one's area is taken for a second cell
SECOND_CELL_AREA = 0.5
# the edge noise (px) assumed for the touching-cells test (`contour.touching_cells`): the outline is
# smoothed over 4 times it (2 px) and pockets shallower than 3 times it (1.5 px) are no waist; a mask's
# staircase is 0.5 px, and images with 0.5 px edge noise (benchmarks/inverse_recovery.py's) pass
TOUCHING_EDGE_NOISE_PX = 0.5


def _as_image(image, name: str) -> np.ndarray:
    """A 2-D float64 array of finite values (an RGB(A) image is converted to grey, ITU-R 601 luma),
    of at most `MAX_IMAGE_PIXELS` pixels."""
    a = np.asarray(image)
    if not (a.dtype == bool or np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
        raise ValueError(f"{name}: expected real intensities (integers or floats), got an array of {a.dtype}")
    if a.ndim >= 2 and a.shape[0] * a.shape[1] > MAX_IMAGE_PIXELS:
        raise ValueError(
            f"{name}: {a.shape[0]} x {a.shape[1]} pixels; at most {MAX_IMAGE_PIXELS} (8192 x 8192) are "
            "outlined: crop the image to the cell"
        )
    if a.ndim == 3 and a.shape[-1] in (3, 4):
        a = a[..., :3].astype(np.float64) @ np.array([0.299, 0.587, 0.114])
    if a.ndim != 2:
        raise ValueError(f"{name}: expected a 2-D array (rows, columns), got shape {a.shape}")
    if min(a.shape) < 3:
        raise ValueError(f"{name}: too small ({a.shape[0]} x {a.shape[1]} pixels); need at least 3 x 3")
    a = a.astype(np.float64)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: {int(np.sum(~np.isfinite(a)))} pixel(s) are NaN or infinite")
    return a


def _object_contour_px(img: np.ndarray, level: float, name: str) -> tuple[np.ndarray, np.ndarray, int]:
    r"""The sub-pixel iso-contour `img = level` around the largest object (`img > level`), in pixels.

    Marching squares (Lorensen & Cline 1987; the 2-D variant of `skimage.measure.find_contours`):
    on every grid cell the crossing of the level is found by linear interpolation between the
    two pixel centres of each cell side, and the crossings are linked into curves. With
    `positive_orientation="high"` every closed curve that encloses high values runs clockwise in
    (x = column, y = row), i.e. has negative signed area; a positive one bounds a hole. Curves
    that end on the image border are open: an object cut by the border. Returns x (column),
    y (row) of the largest closed object curve and the number of other objects (closed curves
    that are not holes), after checking that none of them has `SECOND_CELL_AREA` of its area or
    more and that no border-cut object is larger than it."""
    from skimage import measure

    if not (float(img.min()) < level < float(img.max())):
        raise ValueError(
            f"{name}: empty: no pixel on one side of the level {level:.4g} "
            f"(values in [{img.min():.4g}, {img.max():.4g}]); nothing to outline"
        )
    curves = measure.find_contours(img, level, positive_orientation="high")
    closed, cut = [], []
    for c in curves:
        x, y = c[:, 1], c[:, 0]
        if c.shape[0] >= 4 and np.allclose(c[0], c[-1]):
            a = signed_area(x[:-1], y[:-1])
            if a < 0:  # an object, not a hole
                closed.append((-a, x[:-1], y[:-1]))
        else:
            # an open curve: a part of an object cut by the border; its area closed by the chord
            cut.append(abs(signed_area(x, y)))
    if not closed:
        if cut:
            raise ValueError(
                f"{name}: the object touches the image border ({len(cut)} border-cut component(s), no "
                "closed outline); the whole cell must lie inside the image: crop or pad it"
            )
        raise ValueError(f"{name}: empty: no closed outline found at level {level:.4g}")
    closed.sort(key=lambda t: t[0], reverse=True)
    area, x, y = closed[0]
    cells = [a for a, _, _ in closed if a >= SECOND_CELL_AREA * area]
    if len(cells) > 1:
        raise ValueError(
            f"{name}: found {len(cells)} objects of similar size ({', '.join(f'{a:.0f}' for a in cells)} px^2); "
            "one cell per image expected: crop the image to one cell"
        )
    big_cut = [a for a in cut if a > area]
    if big_cut:
        raise ValueError(
            f"{name}: {len(cut)} component(s) touch the image border and one is larger "
            f"({max(big_cut):.0f} px^2) than the largest closed outline ({area:.0f} px^2): the cell is "
            "probably cut by the border; crop or pad the image so the whole cell lies inside"
        )
    # marching squares can emit (near-)repeated points where the level meets a pixel value exactly
    keep = np.hypot(np.diff(x, append=x[0]), np.diff(y, append=y[0])) > 1e-7
    return x[keep], y[keep], len(closed) - 1


def _refuse_touching(x_px, y_px, view: AbstractView | None, name: str) -> None:
    """Refuse (ValueError) an outline that is cells touching, not one cell (`contour.touching_cells`;
    `view` None: the test that any view passes)."""
    why = touching_cells(x_px, y_px, TOUCHING_EDGE_NOISE_PX, None if view is None else isinstance(view, Silhouette))
    if why is not None:
        seen = "" if view is None else f" (seen as a {view.name})"
        raise ValueError(
            f"{name}: one connected object, but {why}{seen}; one cell per image expected: crop the image to one "
            "cell, or separate the cells in a mask"
        )


def _contour_from_px(x_px, y_px, pixel_size_um: float, n_other: int, name: str, source: str) -> Contour:
    if n_other:
        warnings.warn(f"{name}: {n_other} smaller object(s) ignored; the largest closed outline is used", stacklevel=3)
    return contour_from_arrays(x_px, y_px, "px", pixel_size_um, source=source or name)


def contour_from_mask(
    mask, pixel_size_um, *, smooth_px: float = 0.0, source: str = "", view: AbstractView | None = None
) -> Contour:
    r"""The closed outline of the largest object of a binary mask, in µm.

    `mask`: 2-D array, nonzero (True) inside the cell; pixel (row i, column j) has its centre at
    (x, y) = (j, i) * `pixel_size_um`. The outline is the marching-squares iso-line at 0.5
    (`_object_contour_px`): on a binary mask it runs through the midpoints between inside and
    outside pixel centres, a polygon whose pointwise error is up to half a pixel (the
    staircase) but whose area and moments are those of the pixel set to O(1 px) overall.
    `smooth_px` > 0 first blurs the mask with a Gaussian of that standard deviation (pixels),
    which turns the staircase into a smooth curve (at the cost of a curvature-dependent
    inward shift ~ smooth_px^2 kappa / 2 px). Refused: a non-2-D or non-finite array, an empty
    (or full) mask, an object cut by the image border, a pixel size <= 0 or non-finite.
    Smaller objects are ignored with a warning, one of half the largest area or more is
    refused (a second cell), and so is one object that is cells touching (a waist:
    `contour.touching_cells`, for `view` if given, else by the test every single cell's view passes)."""
    px = parse_length("pixel_size_um", pixel_size_um, "um", per_pixel=True)
    m = _as_image(mask, "mask") != 0.0
    if not m.any():
        raise ValueError("mask: empty (no pixel is inside the cell); nothing to outline")
    img = m.astype(np.float64)
    try:
        smooth = float(smooth_px)
    except (TypeError, ValueError):
        raise ValueError(f"smooth_px: expected a number of pixels >= 0, got {smooth_px!r}") from None
    if not (math.isfinite(smooth) and smooth >= 0.0):
        raise ValueError(f"smooth_px: must be finite and >= 0 pixels (valid range [0, inf)), got {smooth_px!r}")
    if smooth > 0.0:
        from scipy.ndimage import gaussian_filter

        img = gaussian_filter(img, smooth, mode="nearest")
    x, y, n_other = _object_contour_px(img, 0.5, "mask")
    _refuse_touching(x, y, view, "mask")
    return dataclasses.replace(_contour_from_px(x, y, px, n_other, "mask", source), edge_blur_um=smooth * px)


def _cell_is_bright(img: np.ndarray, level: float) -> bool:
    """The background is the side of `level` that holds most of the image's border pixels."""
    border = np.concatenate([img[0], img[-1], img[1:-1, 0], img[1:-1, -1]])
    return bool(np.mean(border > level) < 0.5)


def image_level(image, foreground: str = "auto") -> tuple[float, float, float, bool]:
    r"""The edge level of a grey-level image of one cell on a uniform background.

    Otsu's threshold (Otsu 1979, `skimage.filters.threshold_otsu`) splits the pixels into two
    classes; the level is half-way between their medians (the 50 % point of a blurred step is
    the edge, for any symmetric point-spread function). `foreground`: "bright" or "dark" (the
    cell is brighter / darker than the background) or "auto" (the class that holds most of
    the image border is the background).
    Returns (level, cell value, background value, cell is bright)."""
    from skimage.filters import threshold_otsu

    img = _as_image(image, "image")
    if foreground not in ("auto", "bright", "dark"):
        raise ValueError(f"foreground: must be 'auto', 'bright' or 'dark', got {foreground!r}")
    if float(np.ptp(img)) == 0.0:
        raise ValueError("image: empty: all pixels have the same value; nothing to outline")
    t = float(threshold_otsu(img))
    hi, lo = img[img > t], img[img <= t]
    bright = _cell_is_bright(img, t) if foreground == "auto" else foreground == "bright"
    cell, back = (np.median(hi), np.median(lo)) if bright else (np.median(lo), np.median(hi))
    return 0.5 * float(cell + back), float(cell), float(back), bool(bright)


def contour_from_image(
    image,
    pixel_size_um,
    level: float | None = None,
    *,
    foreground: str = "auto",
    source: str = "",
    view: AbstractView | None = None,
    edge_blur: float | int | str = "auto",
) -> Contour:
    r"""The sub-pixel outline (µm) of the largest cell in a grey-level image.

    The edge is the iso-line `image = level` by marching squares with linear interpolation
    between pixel centres (`_object_contour_px`); `level=None` takes it half-way between the
    cell and background intensities (`image_level`: Otsu classes, medians). For an
    area-fraction (anti-aliased) or blurred image this locates a straight edge to a small
    fraction of a pixel; on a curved edge a Gaussian blur of s px moves the 50 % line inward
    by about s^2 kappa / 2 px. Pixel (row i, column j) is centred at (x, y) = (j, i) * pixel size.
    Refused with a message naming the field: a non-2-D or non-finite image, a uniform image or
    a level outside the pixel range (empty), an object cut by the border, a pixel size <= 0
    or non-finite. Smaller objects are ignored with a warning, one of half the largest area or
    more is refused (a second cell), and so is one object that is cells touching (a waist:
    `contour.touching_cells`, for `view` (`inverse.views`) if given, else by the test that a cell
    in any view passes: a silhouette, or a section whose dimples sit at its poles).

    `edge_blur`: "auto" (default) measures the blur $s$ of the edge from the image (`edge_blur`: the
    intensity profile across the outline fitted by a blurred step) and, when `level` is not given,
    re-traces the outline half-way between the plateaus that fit finds; the contour carries $s$
    (`Contour.edge_blur_um`) and the misfit's model moves the simulated outline inward by
    $\kappa s^2/2$ (`inverse.views`). Each vertex is then moved along its normal to the edge that model
    fits to the pixels about it (`edge_locator.refine_outline`; marching squares' linear interpolation is
    off by a pattern that follows the pixel grid), and $s$ is measured again from the moved outline.
    A length (µm, or with a unit) gives $s$ (the outline stays marching squares'); 0 turns the model off."""
    px = parse_length("pixel_size_um", pixel_size_um, "um", per_pixel=True)
    img = _as_image(image, "image")
    given_level = level is not None
    if level is None:
        level, cell, back, bright = image_level(img, foreground)
    else:
        try:
            level = float(level)
        except (TypeError, ValueError):
            raise ValueError(f"level: expected a finite intensity, got {level!r}") from None
        if not math.isfinite(level):
            raise ValueError(f"level: must be finite (an intensity between the image's min and max), got {level!r}")
        if foreground == "auto":
            bright = _cell_is_bright(img, level)
        elif foreground in ("bright", "dark"):
            bright = foreground == "bright"
        else:
            raise ValueError(f"foreground: must be 'auto', 'bright' or 'dark', got {foreground!r}")
    if not (float(img.min()) < level < float(img.max())):
        raise ValueError(
            f"level: {level:.4g} is outside the image's intensity range [{img.min():.4g}, {img.max():.4g}]"
            ": empty, nothing to outline"
        )
    # the cell must be the high side of the level for the orientation test
    x, y, n_other = _object_contour_px(img if bright else -img, level if bright else -level, "image")
    blur_um = 0.0
    if isinstance(edge_blur, str) and edge_blur == "auto":
        cell, back = image_level(img, foreground)[1:3] if given_level else (cell, back)
        profile = _edge_blur.edge_blur(img, x, y, cell, back)
        if not profile.is_step:
            warnings.warn(
                f"image: the intensity across the cell's edge is not a blurred step (rms misfit "
                f"{profile.misfit:.0%} of the contrast; a halo or refractive rim?): its blur is not corrected; "
                "give edge_blur (the blur in um) if it is known",
                stacklevel=2,
            )
        else:
            half = 0.5 * (profile.cell + profile.background)
            if not given_level and float(img.min()) < half < float(img.max()):
                # the plateaus the profile fit finds, not the Otsu classes' medians (which a wide blur biases)
                x, y, n_other = _object_contour_px(img if bright else -img, half if bright else -half, "image")
                # each vertex where the edge model puts it (no pixel locking); then the blur again, from
                # the moved outline, and the vertices once more with it
                traced = x, y, profile
                for _ in range(2):
                    moved = refine_outline(img, x, y, profile)
                    if moved is None:
                        warnings.warn(
                            "image: the edge model's outline crosses itself (an edge rough on the pixel scale?): "
                            "marching squares' outline is kept, with its pixel locking",
                            stacklevel=2,
                        )
                        x, y, profile = traced
                        break
                    x, y = moved
                    profile = _edge_blur.edge_blur(img, x, y, profile.cell, profile.background)
            blur_um = profile.width_px * px
    elif not (isinstance(edge_blur, (int, float)) and edge_blur == 0):
        blur_um = parse_length("edge_blur", edge_blur, "um", example="0.15 um")
    _refuse_touching(x, y, view, "image")
    return dataclasses.replace(_contour_from_px(x, y, px, n_other, "image", source), edge_blur_um=blur_um)


def read_image(path) -> np.ndarray:
    """An image or mask file as a 2-D float64 array: `.npy` (a 2-D array), `.npz` (its only array,
    or the one named `mask` or `image`), or any format `matplotlib.image.imread` reads (PNG
    natively; RGB(A) is converted to grey). Rows are image rows (row 0 first)."""
    p = os.fspath(path)
    ext = os.path.splitext(p)[1].lower()
    if not os.path.exists(p):
        raise ValueError(f"{p}: no such image file")
    try:
        if ext == ".npy":
            a = np.load(p, allow_pickle=False)
        elif ext == ".npz":
            with np.load(p, allow_pickle=False) as z:
                keys = list(z.keys())
                key = next((k for k in ("mask", "image") if k in keys), keys[0] if len(keys) == 1 else None)
                a = None if key is None else z[key]
        else:
            import matplotlib.image as mpimg

            a = mpimg.imread(p)
    except Exception as err:  # numpy, zipfile and PIL raise many types for unreadable files
        why = "not a NumPy file of numbers" if ext in (".npy", ".npz") else err
        raise ValueError(f"{p}: could not read the image ({why})") from None
    if a is None:
        raise ValueError(f"{p}: holds the arrays {keys}; name the one to read 'mask' or 'image'")
    return _as_image(a, p)


def read_image_frames(path) -> list[np.ndarray]:
    """The frames of an image file as 2-D float64 arrays: every page of a multi-page TIFF (a stack
    from a camera: 8- or 16-bit, or float), else the one image of `read_image`."""
    p = os.fspath(path)
    if os.path.splitext(p)[1].lower() not in (".tif", ".tiff") or not os.path.exists(p):
        return [read_image(p)]
    try:
        from PIL import Image, ImageSequence

        with Image.open(p) as im:
            pages = [np.asarray(page) for page in ImageSequence.Iterator(im)]
    except Exception as err:  # PIL raises many types for unreadable files
        raise ValueError(f"{p}: could not read the image ({err})") from None
    if not pages:
        raise ValueError(f"{p}: a TIFF file without pages")
    return [_as_image(a, p if len(pages) == 1 else f"{p} (page {k})") for k, a in enumerate(pages)]


def observation_from_image(
    image,
    pixel_size_um,
    sigma_edge=None,
    *,
    mask: bool = False,
    level: float | None = None,
    axis: str | float = "major",
    n_points: int | None = None,
    view: AbstractView | str = Silhouette(),
    **kw,
) -> Observation:
    """Image or mask (array or file path, see `read_image`) -> outline -> `meridian_from_contour`.
    `mask=True` treats nonzero pixels as the cell (`contour_from_mask`); otherwise the grey-level
    outline of `contour_from_image` is used (`level`, `foreground` in `kw`). `view`: the image's
    observation model (`inverse.views`; an image is a silhouette unless it is an optical section)."""
    src = ""
    if isinstance(image, (str, os.PathLike)):
        src = os.fspath(image)
        image = read_image(image)
    view = view_from_name(view)
    if mask:
        c = contour_from_mask(image, pixel_size_um, source=src, view=view, **kw)
    else:
        c = contour_from_image(image, pixel_size_um, level, source=src, view=view, **kw)
    return meridian_from_contour(c, sigma_edge, axis, n_points, view=view)
