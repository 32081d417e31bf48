"""The ground a walker on a route can touch: a grid of cells around the route, and the cells the
faces of a mesh overlap."""

import math
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

CORRIDOR_CELLS = 4_000_000  # the most cells a corridor's grid takes (16 MB of counts)
GRID_SIDE = 32_000  # the most cells along a side of a corridor's grid: a cell index is an int16
FACES = 65536  # faces Corridor._blocks bounds at a time
THREADS = min(4, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)
CELLS_ACROSS = 8  # cells across a corridor's half width: finer hugs the route closer, with fewer triangles
WINDOW = 8  # the most cells along a face's range for which a load looks faces up by their first cell


class Corridor:
    """The ground a walker on a route can touch: the cells of an XY grid within `half_width` of it.

    The route is sampled a cell apart, so every point within half_width of it is within
    reach = half_width + cell / 2 of a sample; the cells marked around each sample's are those whose
    nearest point is within reach of that cell's. A vertical ray at a point in a cell meets only
    triangles whose XY bounds overlap that cell, so a tree of the triangles overlapping the cells of
    the points cast answers them as the whole terrain's tree would.
    """

    def __init__(self, route, half_width):
        lo, hi = route.points.min(axis=0), route.points.max(axis=0)
        area = float(np.prod(hi - lo + 2 * half_width))
        side = float((hi - lo).max()) + 2 * half_width
        self.cell = max(half_width / CELLS_ACROSS, math.sqrt(area / CORRIDOR_CELLS), side / (GRID_SIDE - 64))
        samples, _ = route.sample(np.linspace(0.0, route.length, int(route.length / self.cell) + 2))
        reach = half_width + self.cell / 2
        r = int(reach // self.cell) + 1
        offsets = np.stack(np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1)), axis=-1).reshape(-1, 2)
        gap = np.maximum(np.abs(offsets) - 1, 0) * self.cell  # from a cell to the nearest point of another
        offsets = offsets[(gap**2).sum(axis=1) <= reach**2]
        self.origin = samples.min(axis=0) - (r + 1) * self.cell
        at = self.index(samples)
        self.marked = np.zeros(tuple(at.max(axis=0) + r + 2), dtype=bool)
        flat, w = self.marked.ravel(), self.marked.shape[1]  # flat indices: far faster than 2-D ones
        at = at[:, 0] * w + at[:, 1]
        for shift in offsets[:, 0] * w + offsets[:, 1]:
            flat[at + shift] = True

    def index(self, xy):
        """(N, 2) the grid cell each point lies in."""
        return np.floor((np.asarray(xy, dtype=float) - self.origin) / self.cell).astype(np.int64)

    def covers(self, xy):
        """(N,) whether each point lies in a marked cell."""
        at = self.index(xy)
        inside = ((at >= 0) & (at < self.marked.shape)).all(axis=1)
        covered = np.zeros(len(at), dtype=bool)
        covered[inside] = self.marked[at[inside, 0], at[inside, 1]]
        return covered

    def ranges(self, xy, corners, starts, size, eps=0.0):
        """(lo, hi), each (2, F) int32: the first and last cell along each axis of the XY bounds, widened
        by `eps`, of each face (its corners' vertex indices `corners`, face f's from starts[f], `size`
        a face where all have as many, else 0) of vertices `xy` ((2, N): a row per axis); cells off the
        grid count as the row just past its edge."""
        lo, hi = (np.empty((2, len(starts)), dtype=np.int32) for _ in range(2))

        def keep(at, low, high):
            lo[:, at], hi[:, at] = low.T, high.T

        self._blocks(xy, corners, starts, size, eps, keep)
        return lo, hi

    def near(self, xy, corners, starts, size):
        """(F,) a mask of the faces (as `ranges` takes them) whose cell ranges, widened by the largest
        face's range and a cell, meet a marked cell, and of some a little farther: those whose first
        cell lies from that margin past a marked one to the margin and the largest range before it (a
        lookup a face, where testing its whole range takes four). The faces' first cells are kept as
        flat indices a block at a time, without `ranges`'s (2, F) arrays: a large terrain's faces are
        millions."""
        w = self.marked.shape[1] + 2  # the grid padded by a row past its edges, which faces off it stand on
        first = np.empty(len(starts), dtype=np.int32)

        def keep(at, low, high):  # the block's first cells, in place; its largest range
            flat = first[at]
            flat[:] = low[:, 0]
            flat *= w
            flat += low[:, 1]
            flat += w + 1
            return int(np.subtract(high, low, out=high).max(initial=0))

        largest = max(self._blocks(xy, corners, starts, size, 0.0, keep))
        return _dilated(np.pad(self.marked, 1), largest + 1, 2 * largest + 1).ravel().take(first)

    def _blocks(self, xy, corners, starts, size, eps, keep):
        """[keep(faces, lo, hi)] for each block of faces: `ranges`'s first and last cells of the faces of
        slice `faces`, each (n, 2) int16. Faces of one size go FACES at a time, on up to THREADS threads
        (numpy lets go of Python's lock as it works through an array); faces of mixed sizes in one block."""
        with ThreadPoolExecutor(THREADS) as pool:
            low_cells = self._cells_of(xy, -eps, pool.map)
            high_cells = low_cells if eps == 0 else self._cells_of(xy, eps, pool.map)
            if not size:
                low = np.minimum.reduceat(_pairs(low_cells[corners]), starts)
                high = np.maximum.reduceat(_pairs(high_cells[corners]), starts)
                return [keep(slice(None), low, high)]
            # Faces of one size (a grid's quads, a scan's triangles): a corner at a time, FACES faces at
            # a time, whose gathers stay in the processor's cache: a third faster on a large terrain.
            by_corner = corners.reshape(-1, size)

            def block(start):
                part = by_corner[start : start + FACES]
                for k in range(size):
                    below = _pairs(low_cells.take(part[:, k]))
                    above = below if eps == 0 else _pairs(high_cells.take(part[:, k]))
                    if k == 0:
                        lo, hi = below, above.copy() if eps == 0 else above
                    else:
                        np.minimum(lo, below, out=lo)
                        np.maximum(hi, above, out=hi)
                return keep(slice(start, start + FACES), lo, hi)

            return list(pool.map(block, range(0, len(by_corner), FACES)))

    def _cells_of(self, xy, shift, each=map):
        """(N,) int32: the cell of each point + `shift` as two int16 (x, y), clipped to one row past the
        grid's edges: one gather takes both axes. `each`: a map to work the axes out with."""
        cells = np.empty((xy.shape[1], 2), dtype=np.int16)

        def axis(k):
            at = np.subtract(xy[k], self.origin[k] - shift)  # in place from here: no temporaries
            np.floor(np.divide(at, self.cell, out=at), out=at)
            cells[:, k] = np.clip(at, -1, self.marked.shape[k], out=at)

        list(each(axis, range(2)))
        return cells.view(np.int32).ravel()

    def overlapping(self, lo, hi):
        """A test of faces by their cell ranges (`ranges`: within a row past the grid's edges): given a
        grid the shape of `marked`, (F,) whether each face's range holds a True cell of it. Only the faces
        whose first cell lies within the largest range before a True one are tested cell by cell (a
        load's cells are few, a corridor's faces many), unless a face's range is over WINDOW cells."""
        w = self.marked.shape[1] + 2  # the grid padded by the rows past its edges, which faces off it stand on
        first = (lo[0] + 1) * w + lo[1] + 1  # flat indices: far faster than 2-D ones
        largest = int((hi - lo).max(initial=0))

        def test(cells):
            grid = np.pad(cells, 1)
            if largest >= WINDOW:  # a face as wide as the corridor: windows that large cost more than they save
                return _holds(grid, lo, hi)
            maybe = np.flatnonzero(_reaching(grid, largest).take(first))
            hit = np.zeros(len(first), dtype=bool)
            hit[maybe] = _holds(grid, lo[:, maybe], hi[:, maybe])
            return hit

        return test


def _reaching(grid, reach):
    """(grid.size,) whether a True cell of bool `grid` lies from each cell to `reach` cells after it,
    along both axes: the few True cells' windows marked, or a summed-area count where they are many."""
    rows, cols = np.nonzero(grid)
    if len(rows) * (reach + 1) ** 2 > grid.size:
        return _dilated(grid, 0, reach).ravel()
    out = np.zeros(grid.shape, dtype=bool)
    for dr in range(reach + 1):
        for dc in range(reach + 1):
            out[np.maximum(rows - dr, 0), np.maximum(cols - dc, 0)] = True  # clipped: the edge cell is in the window
    return out.ravel()


def _holds(grid, lo, hi):
    """(F,) whether each face's cell range (lo, hi: (2, F) int32, within a row past the edges) holds a
    True cell of bool `grid` (padded by that row): its four corner cells; the middles too of ranges of
    three cells (a grid's quads); a summed-area count for wider ones."""
    w, flat = grid.shape[1], grid.ravel()
    a1, b1 = lo[1] + 1, hi[1] + 1
    widest = np.maximum(hi[0] - lo[0], b1 - a1)
    ra, rb = (lo[0] + 1) * w, (hi[0] + 1) * w
    hit = _any_of(flat, (ra + a1, ra + b1, rb + a1, rb + b1))  # ranges of 2 cells at most
    three = np.flatnonzero(widest == 2)
    if len(three):
        rm, am = ((lo[0, three] + hi[0, three]) // 2 + 1) * w, (a1[three] + b1[three]) // 2
        ra3, rb3, a3, b3 = ra[three], rb[three], a1[three], b1[three]
        hit[three] |= _any_of(flat, (rm + a3, rm + am, rm + b3, ra3 + am, rb3 + am))
    wide = np.flatnonzero(widest > 2)
    if len(wide):
        counts = np.pad(grid.cumsum(0, dtype=np.int32).cumsum(1), ((1, 0), (1, 0))).ravel()
        ra, rb, a, b = (lo[0, wide] + 1) * (w + 1), (hi[0, wide] + 2) * (w + 1), a1[wide], b1[wide] + 1
        hit[wide] = counts[rb + b] - counts[ra + b] - counts[rb + a] + counts[ra + a] > 0
    return hit


def _any_of(flat, indices):
    """Whether any of flat[i] holds, for each of the index arrays `indices` alike."""
    out = flat[indices[0]]
    for at in indices[1:]:
        out |= flat[at]
    return out


def _pairs(cells):
    """(N, 2) int16 (x, y) cells of _cells_of's int32 ones."""
    return cells.view(np.int16).reshape(-1, 2)


def _dilated(cells, below, above):
    """A bool grid: whether any True cell of `cells` lies from `below` cells before each cell to `above`
    after it, along both axes."""
    n, m = cells.shape
    b0, b1 = min(below, n), min(below, m)  # a window reaching past the grid's side reaches no farther
    k0, k1 = b0 + min(above, n) + 1, b1 + min(above, m) + 1
    table = np.zeros((n + k0, m + k1), dtype=np.int32)  # a summed-area table of cells padded by the window
    table[b0 + 1 : b0 + 1 + n, b1 + 1 : b1 + 1 + m] = cells
    table = table.cumsum(0).cumsum(1)
    return (table[k0:, k1:] - table[:n, k1:] - table[k0:, :m] + table[:n, :m]) > 0
