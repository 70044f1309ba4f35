import numpy as np
import pytest

GROUND_ORIGIN = (2600000.0, 1200000.0)


def ground_plane_m(x_m, y_m):
    """The known ground under the 'other source' survey: 420 m, rising 5 % east, 2 % north."""
    return (
        420.0
        + 0.05 * (np.asarray(x_m) - GROUND_ORIGIN[0])
        + 0.02 * (np.asarray(y_m) - GROUND_ORIGIN[1])
    )


@pytest.fixture(scope="session")
def other_source_las(tmp_path_factory):
    """A LAS as another tool would write it: point format 6, LAS 1.4, odd scales and
    offsets, an EPSG:2056 CRS VLR, and 20 % vegetation points 0.3-2 m above the ground."""
    import laspy
    from pyproj import CRS

    rng = np.random.default_rng(11)
    n = 60_000
    x = GROUND_ORIGIN[0] + rng.random(n) * 12.0
    y = GROUND_ORIGIN[1] + rng.random(n) * 8.0
    z = ground_plane_m(x, y) + rng.normal(0.0, 0.005, n)
    vegetation = rng.random(n) < 0.2
    z[vegetation] += rng.uniform(0.3, 2.0, int(vegetation.sum()))
    header = laspy.LasHeader(point_format=6, version="1.4")
    header.scales = np.array([0.0025, 0.0025, 0.001])
    header.offsets = np.array([2599990.5, 1199995.25, 400.0])
    header.add_crs(CRS.from_epsg(2056))
    las = laspy.LasData(header)
    las.x, las.y, las.z = x, y, z
    las.classification = np.where(vegetation, 3, 2).astype(np.uint8)
    path = tmp_path_factory.mktemp("survey") / "other_source.las"
    las.write(path)
    return path
