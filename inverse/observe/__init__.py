r"""Observed shapes: contour files -> validated closed contours -> axisymmetric meridians.

An observation of an axisymmetric capsule is a *side view*: a closed curve in the image
plane that contains the symmetry axis (both halves of the meridian). This subpackage

1. reads it (`files`: `read_contours`, `read_contour`, `contour_from_arrays`): columns `x, y`
   in a length unit, or in pixels with a pixel size, optionally with a `frame` and/or `time`
   column; the unit must be stated (argument, `# units:` comment or column names such as
   `x_um`), never guessed; or outlines it in an image or mask (`images`: `contour_from_image`,
   `contour_from_mask`, marching squares);
2. validates it (`contour`: `validate_closed_contour`): at least 16 points, finite, no repeated
   points, closed, without gaps, one outline, not self-intersecting; each failure is a
   `ValueError` naming the problem;
3. turns it into a meridian (`meridian`: `meridian_from_contour`): area centroid and principal
   axes of the enclosed region (exact polygon moments, so independent of how densely the edge
   is sampled), the symmetry axis chosen as the major or minor principal axis or given as an
   angle, the curve split where the axis crosses it into its two halves, both halves
   resampled at the same normalised arc length and averaged, and the result scaled by its
   own equivalent radius $a=(3V/4\pi)^{1/3}$ and centred on its volume centroid: the
   simulation's length unit and axial gauge (a contour of more than `MAX_CONTOUR_POINTS`
   points is binned to that many first).

The `Observation` it returns holds the averaged meridian from north to south pole (r >= 0)
in units of $a$, arc-length weights and the edge noise in units of $a$; `Observation.nodes(n)`
gives it at the spectral nodes $\theta_j=\pi j/n$ with the right parity (r odd, y even), e.g.
to use an observed rest shape. `inverse.synthetic.synthetic_contour` does the reverse (a
simulated meridian -> a noisy side-view contour in µm) for examples and tests; it is
re-exported here.
"""

# synthetic data lives in inverse.synthetic (which imports this package only inside calibrate_jitter)
from ..synthetic import synthetic_contour as synthetic_contour
from .contour import MIN_POINTS as MIN_POINTS
from .contour import Contour as Contour
from .contour import polygon_moments as polygon_moments
from .contour import signed_area as signed_area
from .contour import validate_closed_contour as validate_closed_contour
from .files import PIXEL_UNITS as PIXEL_UNITS
from .files import contour_from_arrays as contour_from_arrays
from .files import read_contour as read_contour
from .files import read_contours as read_contours
from .images import contour_from_image as contour_from_image
from .images import contour_from_mask as contour_from_mask
from .images import image_level as image_level
from .images import observation_from_image as observation_from_image
from .images import read_image as read_image
from .images import read_image_frames as read_image_frames
from .meridian import MAX_CONTOUR_POINTS as MAX_CONTOUR_POINTS
from .meridian import Observation as Observation
from .meridian import meridian_from_contour as meridian_from_contour
from .meridian import read_observation as read_observation
