"""Occupancy grid, grid shortest path, navigation value φ and waypoints (SPEC §2 steps 1–5).

Positions are metres; batches of points are arrays (n, 2). The pipeline of
:func:`plan_route` (one start) / :func:`plan_routes` (every start, sharing one grid):

1. inflate the obstacles by e (:func:`neuroplan.geometry.inflation_radius`, SPEC §2 step 1);
2. a regular grid of edge ``grid_cell`` over the box; a cell is free when its centre is
   outside every inflated obstacle (the closed polygon: a centre on the boundary is not
   free) and at least e inside the box (step 2). The grid size is checked against
   ``max_grid_cells`` before anything is allocated;
3. the 8-connected graph of free cells, edge weights cell and cell·√2 (step 3). Choices:
   a diagonal move needs both orthogonal neighbours free (no corner cutting), and an edge
   whose segment meets the interior of an inflated obstacle is dropped (it can happen near
   the rounded corners of the inflated polygons, where two free centres can see the
   polygon between them). Every edge of the graph is therefore a visible segment, and so is
   every step of the grid path: the waypoint walk below always advances. The goal is a
   virtual node joined to the free cells within ``SNAP_CELLS`` cells of the exact goal
   position that it sees (weight = their distance); ``scipy.sparse.csgraph.dijkstra`` from
   that node gives φ (the grid geodesic distance to the goal) for every cell, and its
   predecessors lead from any cell to the goal;
4. the start joins the visible free cells within ``SNAP_CELLS`` cells the same way; the
   path is [exact start, cell centres ..., exact goal] and the waypoints are chosen on it
   as in the paper's §V-A (step 4, :func:`select_waypoints`);
5. radii r_j = min(r_max, factor · distance to the nearest other waypoint) (step 5);
6. one corridor per waypoint segment (SPEC §2.1, :func:`neuroplan.geometry.corridors`).

Bad inputs raise :class:`~neuroplan.config.ConfigError` naming the terrain file and key
('box' for a grid that is too large, 'starts[i]' / 'goal' for a position inside an inflated
obstacle or too close to the box edge, 'goal' when no path exists).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import shapely
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from ..config import ConfigError, Terrain
from .geometry import (
    Cell,
    corridors,
    inflate,
    inflation_radius,
    obstacle_union,
    smoothing_margin,
    vehicle_clearance,
    visible_from,
)

#: the exact start / goal positions join the free cells within this many cell edges
SNAP_CELLS = 2.5
_MIN_WEIGHT = 1e-12  # csgraph needs strictly positive explicit edge weights


class NoRouteError(ConfigError):
    """No path through the free space from a start to the goal (SPEC §9): bad input for an
    experiment of one terrain; in an experiment of several, the driver makes the start's
    cases ``unreachable`` results instead (revision 3)."""


# ----------------------------------------------------------------------------- grid
@dataclass(frozen=True, eq=False)
class NavigationGrid:
    """The occupancy grid and the navigation value φ (m) of every free cell (SPEC §2 steps 2–3).

    Cell (iy, ix) has centre (xmin + (ix + ½)·cell, ymin + (iy + ½)·cell) and flat index
    iy·nx + ix; node ``n_cells`` is the virtual goal node. ``dist`` (n_cells + 1,) is the
    grid geodesic distance to the exact goal (inf for blocked or unreachable cells) and
    ``pred`` the next node on a shortest path to the goal (−9999 for none).
    """

    box: tuple[float, float, float, float]
    cell: float
    nx: int
    ny: int
    free: np.ndarray  # (ny, nx) bool
    goal: np.ndarray  # (2,)
    dist: np.ndarray
    pred: np.ndarray
    union: shapely.Geometry  # prepared union of the inflated obstacles
    e: float
    free_index: np.ndarray = field(repr=False)  # flat indices of free cells
    tree: cKDTree = field(repr=False)  # over the centres of free cells

    @property
    def n_cells(self) -> int:
        return self.nx * self.ny

    @property
    def goal_node(self) -> int:
        return self.n_cells

    def centres(self, idx) -> np.ndarray:
        """Centres (n, 2) of flat cell indices ``idx``."""
        idx = np.asarray(idx)
        iy, ix = np.divmod(idx, self.nx)
        return np.stack([self.box[0] + (ix + 0.5) * self.cell, self.box[2] + (iy + 0.5) * self.cell], axis=-1)

    def snap_candidates(self, p) -> tuple[np.ndarray, np.ndarray]:
        """Free cells within SNAP_CELLS cell edges of p that p sees: (flat indices, distances m)."""
        p = np.asarray(p, float)[:2]
        k = np.asarray(self.tree.query_ball_point(p, SNAP_CELLS * self.cell), dtype=int)
        if k.size == 0:
            return k, np.zeros(0)
        idx = self.free_index[k]
        c = self.centres(idx)
        vis = visible_from(p, c, self.union)
        return idx[vis], np.linalg.norm(c[vis] - p, axis=1)

    def phi(self, p) -> float:
        """Navigation value φ(p) in metres: grid geodesic distance to the goal (SPEC §2 step 3).

        Exact for the goal (0) and for free-cell centres (their Dijkstra distance). Elsewhere
        min over the free cells c near p that p sees of |p − c| + φ(c) (the rule that joins
        the start to the grid); if there is none, |p − c| + φ(c) for the nearest free cell.
        """
        p = np.asarray(p, float)[:2]
        if np.linalg.norm(p - self.goal) <= 1e-9:
            return 0.0
        d0, k0 = self.tree.query(p)
        c0 = int(self.free_index[k0])
        if d0 <= 1e-9:
            return float(self.dist[c0])
        idx, d = self.snap_candidates(p)
        vals = d + self.dist[idx]
        # the goal itself, when near and visible
        dg = float(np.linalg.norm(p - self.goal))
        if dg <= SNAP_CELLS * self.cell and visible_from(p, self.goal[None, :], self.union)[0]:
            vals = np.append(vals, dg)
        vals = vals[np.isfinite(vals)]
        if vals.size:
            return float(vals.min())
        return float(d0 + self.dist[c0])

    def path_to_goal(self, idx: int) -> list[int]:
        """Flat cell indices from cell ``idx`` along predecessors to (excluding) the goal node."""
        out = [int(idx)]
        while True:
            nxt = int(self.pred[out[-1]])
            if nxt < 0:
                raise RuntimeError("broken predecessor chain")  # unreachable: dist was finite
            if nxt == self.goal_node:
                return out
            out.append(nxt)


def grid_shape(box, cell: float) -> tuple[int, int]:
    xmin, xmax, ymin, ymax = map(float, box)
    return int(math.ceil((xmax - xmin) / cell - 1e-9)), int(math.ceil((ymax - ymin) / cell - 1e-9))


def check_grid_size(terrain: Terrain, cell: float, max_cells: int) -> tuple[int, int]:
    """(nx, ny) of the grid, or ConfigError(terrain file, 'box') when it exceeds ``max_cells``."""
    nx, ny = grid_shape(terrain.box, cell)
    if nx * ny > max_cells:
        raise ConfigError(terrain.source, "box",
                          f"the box needs a grid of {nx} x {ny} = {nx * ny} cells of {cell:g} m, "
                          f"more than geometry.max_grid_cells = {max_cells}")
    return nx, ny


def check_position(terrain: Terrain, key: str, p, e: float, union) -> None:
    """ConfigError(terrain file, key) when p is inside an inflated obstacle or closer than e to the box edge."""
    x, y = float(p[0]), float(p[1])
    xmin, xmax, ymin, ymax = terrain.box
    if shapely.intersects_xy(union, x, y):
        raise ConfigError(terrain.source, key, f"position ({x:g}, {y:g}) is inside an inflated obstacle (e = {e:.3f} m)")
    gap = min(x - xmin, xmax - x, y - ymin, ymax - y)
    if gap < e - 1e-12:
        raise ConfigError(terrain.source, key, f"position ({x:g}, {y:g}) is {gap:.3f} m from the box edge, "
                                               f"closer than the inflation e = {e:.3f} m")


def _edges(free: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """8-connected edges between free cells (i, j, weight m); each undirected edge once.

    A diagonal move needs both orthogonal neighbours free (no corner cutting).
    """
    ny, nx = free.shape
    flat = np.arange(ny * nx).reshape(ny, nx)
    I, J, W = [], [], []
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        ys = slice(0, ny - dy)
        ys2 = slice(dy, ny)
        xs = slice(max(0, -dx), nx - max(0, dx))
        xs2 = slice(max(0, dx), nx + min(0, dx))
        ok = free[ys, xs] & free[ys2, xs2]
        if dx and dy:
            ok &= free[ys, xs2] & free[ys2, xs]  # both orthogonal neighbours free
        I.append(flat[ys, xs][ok])
        J.append(flat[ys2, xs2][ok])
        W.append(np.full(int(ok.sum()), cell * (math.sqrt(2.0) if dx and dy else 1.0)))
    return np.concatenate(I), np.concatenate(J), np.concatenate(W)


def build_grid(terrain: Terrain, e: float, inflated, geom_cfg: dict) -> NavigationGrid:
    """Occupancy grid, graph and φ for the terrain's goal (SPEC §2 steps 2–3)."""
    cell = float(geom_cfg["grid_cell"])
    nx, ny = check_grid_size(terrain, cell, int(geom_cfg["max_grid_cells"]))
    union = obstacle_union(inflated)
    goal = np.asarray(terrain.goal, float)[:2]
    check_position(terrain, "goal", goal, e, union)
    xmin, xmax, ymin, ymax = terrain.box
    xs = xmin + (np.arange(nx) + 0.5) * cell
    ys = ymin + (np.arange(ny) + 0.5) * cell
    X, Y = np.meshgrid(xs, ys)  # (ny, nx)
    free = (X >= xmin + e) & (X <= xmax - e) & (Y >= ymin + e) & (Y <= ymax - e)
    free &= ~shapely.intersects_xy(union, X, Y)
    I, J, W = _edges(free, cell)
    # drop edges whose segment meets an inflated interior: only near the obstacles
    near_geom = shapely.buffer(union, 1.5 * cell) if not union.is_empty else union
    if not near_geom.is_empty:
        shapely.prepare(near_geom)
        near = shapely.intersects_xy(near_geom, X, Y).ravel()
        check = near[I] | near[J]
        if check.any():
            pc = np.column_stack([X.ravel(), Y.ravel()])
            ci = np.flatnonzero(check)
            lines = shapely.linestrings(np.stack([pc[I[ci]], pc[J[ci]]], axis=1))
            hit = shapely.intersects(union, lines)  # prepared geometry first (see geometry._meets_interior)
            h = np.flatnonzero(hit)
            if h.size:
                hit[h] = ~shapely.touches(union, lines[h])
            keep = np.ones(len(I), bool)
            keep[ci[hit]] = False
            I, J, W = I[keep], J[keep], W[keep]
    n = nx * ny
    free_index = np.flatnonzero(free.ravel())
    if free_index.size == 0:
        raise ConfigError(terrain.source, "obstacles", f"no free grid cell: the inflated obstacles (e = {e:.3f} m) fill the box")
    pts = np.column_stack([X.ravel()[free_index], Y.ravel()[free_index]])
    tree = cKDTree(pts)
    # virtual goal node n, joined to the visible free cells near the goal
    k = np.asarray(tree.query_ball_point(goal, SNAP_CELLS * cell), dtype=int)
    gidx = free_index[k] if k.size else k
    if gidx.size:
        vis = visible_from(goal, pts[k], union)
        gidx = gidx[vis]
        gd = np.linalg.norm(pts[k][vis] - goal, axis=1)
    if gidx.size == 0:
        raise ConfigError(terrain.source, "goal", f"no free grid cell within {SNAP_CELLS * cell:.3f} m sees the goal "
                                                  f"(inflation e = {e:.3f} m)")
    I = np.concatenate([I, np.full(gidx.size, n)])
    J = np.concatenate([J, gidx])
    W = np.concatenate([W, np.maximum(gd, _MIN_WEIGHT)])
    graph = coo_matrix((W, (I, J)), shape=(n + 1, n + 1)).tocsr()
    dist, pred = dijkstra(graph, directed=False, indices=n, return_predecessors=True)
    union_ro = union
    return NavigationGrid(tuple(map(float, terrain.box)), cell, nx, ny, free, goal, dist, pred, union_ro, float(e),
                          free_index, tree)


# ----------------------------------------------------------------------------- waypoints
def select_waypoints(path: np.ndarray, union) -> np.ndarray:
    """Waypoint preprocessing of the paper's §V-A (SPEC §2 step 4), on path points (n, 2).

    From A = path[0] (the start): if the goal path[-1] is visible, append it and stop;
    otherwise walk along the path to the last point B such that the path point after B is
    not visible from A, append B, set A = B and repeat. Consecutive path points see each
    other (every grid edge is a visible segment), so B is always beyond A.
    """
    path = np.asarray(path, float)
    n = len(path)
    out: list[np.ndarray] = []
    a = 0
    while True:
        if a == n - 1:
            break
        vis = visible_from(path[a], path[a + 1:], union)
        if vis[-1]:
            out.append(path[-1])
            break
        first_blocked = int(np.argmin(vis))  # offset into path[a+1:]
        b = a + first_blocked  # the point before the first invisible one
        if b <= a:  # cannot happen with a visible-edge path; advance one point to be safe
            b = a + 1
        out.append(path[b])
        a = b
    return np.array(out).reshape(-1, 2)


def prune_waypoints(start, waypoints: np.ndarray, obstacles, need_m: float) -> np.ndarray:
    """Skip bunched waypoints (revision 2): drop waypoint j (never the goal) when its
    neighbours p_{j-1} and p_{j+1} (p_0 = start) see each other through the free space,
    i.e. the segment between them keeps ``need_m`` from every (uninflated) obstacle:
    need_m = c + m_s + corridor_margin_extra is exactly the clearance the segment's corridor
    needs (SPEC §2.1, :func:`~neuroplan.geometry.grow_rectangle`). Repeated greedily
    along the chain until no waypoint can go.

    The visibility walk of :func:`select_waypoints` (against obstacles inflated by e, up to
    0.5 m) puts 2-3 waypoints 0.3-0.4 m apart round an inflated corner; their discs (0.45 x
    the spacing) shrink to 0.13-0.16 m and the vehicle stalls beside them. After the skip
    the chain still satisfies SPEC §2 step 5 for the free space the planner uses (each
    segment lies in its corridor), phi still decreases along it, and the goal stays last.
    """
    chain = [np.asarray(start, float)[:2]] + [np.asarray(w, float) for w in np.asarray(waypoints, float).reshape(-1, 2)]
    polys = [shapely.Polygon(np.asarray(o, float)) for o in obstacles]
    union = shapely.union_all(polys) if polys else None
    j = 1
    while j < len(chain) - 1:
        seg = shapely.LineString([chain[j - 1], chain[j + 1]])
        if union is None or float(shapely.distance(seg, union)) >= need_m:
            del chain[j]
            j = max(1, j - 1)  # the previous waypoint may now be skippable too
        else:
            j += 1
    return np.array(chain[1:]).reshape(-1, 2)


def waypoint_radii(waypoints: np.ndarray, r_max: float, factor: float) -> np.ndarray:
    """r_j = min(r_max, factor · distance to the nearest other waypoint) (SPEC §2 step 5)."""
    w = np.asarray(waypoints, float).reshape(-1, 2)
    if len(w) == 1:
        return np.array([float(r_max)])
    d = np.linalg.norm(w[:, None, :] - w[None, :, :], axis=2)
    np.fill_diagonal(d, np.inf)
    return np.minimum(float(r_max), float(factor) * d.min(axis=1))


# ----------------------------------------------------------------------------- route
@dataclass(frozen=True, eq=False)
class Route:
    """Everything the planner needs about one start of one terrain (SPEC §2, §2.1). Metres.

    ``path`` (n, 2) runs from the exact start to the exact goal through free-cell centres;
    ``path_phi`` (n,) is φ along it (strictly decreasing). ``waypoints`` (N, 2) end at the
    goal; ``waypoint_phi`` (N,) and ``radii`` (N,). ``cells`` holds one corridor per segment
    [p̄_{j−1}, p̄_j] (p̄_0 = start): cells[j] ends at waypoint j (0-based); use
    :func:`neuroplan.geometry.cells_for_waypoint`. ``union`` is the prepared union of the
    inflated obstacles (pass it to ``segment_visible`` for fast repeated checks).
    """

    terrain: Terrain
    start_index: int
    start: np.ndarray  # (3,) x, y, psi
    goal: np.ndarray  # (3,)
    e: float
    inflated: list
    path: np.ndarray
    path_length: float
    waypoints: np.ndarray
    radii: np.ndarray
    cells: list[Cell]
    beta: float
    clearance: float = 0.0
    smoothing_margin: float = 0.0
    corridor_margin: float = 0.0
    path_phi: np.ndarray = field(default_factory=lambda: np.zeros(0))
    waypoint_phi: np.ndarray = field(default_factory=lambda: np.zeros(0))
    union: shapely.Geometry | None = field(default=None, repr=False)
    grid: NavigationGrid | None = field(default=None, repr=False)

    @property
    def n_waypoints(self) -> int:
        return len(self.waypoints)

    def phi(self, p) -> float:
        """Grid navigation value φ(p) in metres (see :meth:`NavigationGrid.phi`)."""
        return self.grid.phi(p)


def _route_from_grid(terrain: Terrain, grid: NavigationGrid, inflated: list, start_index: int, clearance: float,
                     geom_cfg: dict) -> Route:
    if not 0 <= start_index < len(terrain.starts):
        raise ConfigError(terrain.source, "starts", f"start index {start_index} out of range ({len(terrain.starts)} starts)")
    key = f"starts[{start_index}]"
    start = np.asarray(terrain.starts[start_index], float)
    s = start[:2]
    check_position(terrain, key, s, grid.e, grid.union)
    idx, d = grid.snap_candidates(s)
    if idx.size == 0:
        raise ConfigError(terrain.source, key, f"no free grid cell within {SNAP_CELLS * grid.cell:.3f} m sees the start "
                                               f"(inflation e = {grid.e:.3f} m)")
    total = d + grid.dist[idx]
    if not np.isfinite(total).any():
        raise NoRouteError(terrain.source, "goal", f"no path from start {start_index} ({s[0]:g}, {s[1]:g}) to the goal "
                                                   f"({grid.goal[0]:g}, {grid.goal[1]:g}) through the free space "
                                                   f"(obstacles inflated by e = {grid.e:.3f} m)")
    k = int(np.argmin(total))
    cells_idx = grid.path_to_goal(int(idx[k]))
    centres = grid.centres(cells_idx)
    path = np.vstack([s[None, :], centres, grid.goal[None, :]])
    phis = np.concatenate([[total[k]], grid.dist[cells_idx], [0.0]])
    # snap the grid path ends to the exact positions: drop a centre that coincides with them
    keep = np.ones(len(path), bool)
    keep[1:-1] = (np.linalg.norm(centres - s, axis=1) > 1e-9) & (np.linalg.norm(centres - grid.goal, axis=1) > 1e-9)
    path, phis = path[keep], phis[keep]
    path_length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    waypoints = select_waypoints(path, grid.union)
    beta = float(geom_cfg["beta"])
    m_s = smoothing_margin(beta)
    margin = m_s + float(geom_cfg["corridor_margin_extra"])
    if geom_cfg["prune_waypoints"]:
        waypoints = prune_waypoints(s, waypoints, terrain.obstacles, clearance + margin)
    # φ of each waypoint: its value on the path (waypoints are path points)
    pos = {tuple(p): i for i, p in enumerate(path)}
    wphi = np.array([phis[pos[tuple(w)]] for w in waypoints])
    radii = waypoint_radii(waypoints, geom_cfg["waypoint_radius_max"], geom_cfg["waypoint_radius_factor"])
    cells = corridors(s, waypoints, terrain.obstacles, terrain.box, clearance, margin,
                      free_space=terrain.free_space, source=terrain.source)
    for a in (path, waypoints, radii, phis, wphi, start):
        a.setflags(write=False)
    return Route(terrain=terrain, start_index=int(start_index), start=start, goal=np.asarray(terrain.goal, float).copy(),
                 e=grid.e, inflated=inflated, path=path, path_length=path_length, waypoints=waypoints, radii=radii,
                 cells=cells, beta=beta, clearance=clearance, smoothing_margin=m_s, corridor_margin=margin,
                 path_phi=phis, waypoint_phi=wphi, union=grid.union, grid=grid)


def prepare_grid(terrain: Terrain, vehicle, geom_cfg: dict) -> tuple[NavigationGrid, list, float]:
    """Inflation, grid and φ shared by every start of a terrain: (grid, inflated polygons, clearance m)."""
    e = inflation_radius(terrain, vehicle, geom_cfg)
    check_grid_size(terrain, float(geom_cfg["grid_cell"]), int(geom_cfg["max_grid_cells"]))
    inflated = inflate(terrain.obstacles, e)
    grid = build_grid(terrain, e, inflated, geom_cfg)
    return grid, inflated, vehicle_clearance(vehicle)


def plan_route(terrain: Terrain, vehicle, geom_cfg: dict, start_index: int) -> Route:
    """The route of start ``start_index``: grid path, waypoints, radii, corridors (SPEC §2, §2.1).

    ``vehicle``: a :class:`~neuroplan.vehicles.base.Vehicle` (or a VehicleSpec); ``geom_cfg``:
    the ``geometry`` section of the defaults.
    """
    grid, inflated, c = prepare_grid(terrain, vehicle, geom_cfg)
    return _route_from_grid(terrain, grid, inflated, start_index, c, geom_cfg)


def plan_routes(terrain: Terrain, vehicle, geom_cfg: dict) -> list[Route]:
    """:func:`plan_route` for every start of the terrain, building the grid once."""
    grid, inflated, c = prepare_grid(terrain, vehicle, geom_cfg)
    return [_route_from_grid(terrain, grid, inflated, i, c, geom_cfg) for i in range(len(terrain.starts))]


def try_routes(terrain: Terrain, vehicle, geom_cfg: dict) -> list[Route | NoRouteError]:
    """:func:`plan_routes`, except that a start with no path to the goal gives its
    :class:`NoRouteError` in its place instead of raising (every other bad input raises)."""
    grid, inflated, c = prepare_grid(terrain, vehicle, geom_cfg)
    out: list[Route | NoRouteError] = []
    for i in range(len(terrain.starts)):
        try:
            out.append(_route_from_grid(terrain, grid, inflated, i, c, geom_cfg))
        except NoRouteError as exc:
            out.append(exc)
    return out
