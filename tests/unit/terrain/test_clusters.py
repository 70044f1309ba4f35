import numpy as np

from terrain.clusters import lowest_cluster_mean, median_per_cell, sort_by_cell_then_height


def test_sort_orders_by_cell_then_height_and_keeps_heights():
    cell = np.array([2, 0, 2, 1, 0])
    z = np.array([5.0, 3.0, 4.0, 7.0, 1.0])
    cell_sorted, z_sorted = sort_by_cell_then_height(cell, z, n_cells=3)
    assert cell_sorted.tolist() == [0, 0, 1, 2, 2]
    np.testing.assert_allclose(z_sorted, [1.0, 3.0, 7.0, 4.0, 5.0], rtol=0, atol=1e-12)


def test_huge_height_span_falls_back_to_exact_lexsort():
    cell = np.array([1, 1, 0, 0])
    z = np.array([1e12, 0.0, 2.0, 1.0])
    cell_sorted, z_sorted = sort_by_cell_then_height(cell, z, n_cells=2)
    assert cell_sorted.tolist() == [0, 0, 1, 1]
    assert z_sorted.tolist() == [1.0, 2.0, 0.0, 1e12]


def test_highest_key_of_the_last_cell_stays_in_that_cell():
    n_cells = 50_000_000
    cell = np.array([n_cells - 1, n_cells - 1, 0])
    z = np.array([10.0, 0.0, 0.0])
    cell_sorted, _ = sort_by_cell_then_height(cell, z, n_cells=n_cells)
    assert cell_sorted.tolist() == [0, n_cells - 1, n_cells - 1]


def test_cluster_statistics_per_cell():
    cell = np.array([0, 0, 0, 1, 1, 1, 1])
    z = np.array([1.0, 1.01, 3.0, 2.0, 2.02, 2.04, 2.06])
    lowest = lowest_cluster_mean(cell, z, n_cells=3, min_points=2, tolerance_m=0.05)
    np.testing.assert_allclose(lowest, [1.005, 2.03, np.nan], rtol=0, atol=1e-12)
    median = median_per_cell(cell, z, n_cells=3, min_points=3)
    np.testing.assert_allclose(median, [1.01, 2.03, np.nan], rtol=0, atol=1e-12)
