"""Terrain maps (SPEC §2, §7, Fig. 5 / Fig. 10 backgrounds) and the ``neuroplan terrain`` command.

:func:`draw_terrain` draws a :class:`~neuroplan.config.Terrain` or a
:class:`~neuroplan.gridpath.Route` on a matplotlib ``Axes`` (metres, equal aspect).
:func:`terrain_command` computes the routes of every start, prints the waypoint table
(Table I's data: start, waypoint, x, y, radius, φ, number of waypoints and path length) and
optionally writes one PNG (atomically: a temporary file in the target folder, then renamed).
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path
from typing import Iterable

import numpy as np
import shapely
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle, PathPatch
from matplotlib.patches import Polygon as MplPolygon
from matplotlib.path import Path as MplPath

from ..config import ConfigError, Terrain, load_defaults, load_terrain, load_vehicle

#: every layer draw_terrain knows
LAYERS = ("map", "box", "obstacles", "inflated", "corridors", "path", "waypoints", "starts", "goal")
#: grey levels of the map layer: free, occupied, unknown (as map_server's images draw them)
MAP_GREYS = (1.0, 0.0, 0.80)

OBSTACLE_COLOR = "0.25"
INFLATED_COLOR = "0.85"
PATH_COLOR = "tab:blue"
WAYPOINT_COLOR = "tab:red"
START_COLOR = "tab:green"
GOAL_COLOR = "tab:purple"


def _polygon_rings(geom) -> list[np.ndarray]:
    """Exterior rings (n, 2) of a shapely Polygon / MultiPolygon."""
    if geom.is_empty:
        return []
    parts = getattr(geom, "geoms", [geom])
    return [np.asarray(p.exterior.coords) for p in parts]


def _region_patch(geom, **kw) -> PathPatch:
    """One patch for a shapely (Multi)Polygon, holes included (a compound path)."""
    verts, codes = [], []
    for poly in getattr(geom, "geoms", [geom]) if not geom.is_empty else []:
        for ring in (poly.exterior, *poly.interiors):
            xy = np.asarray(ring.coords)
            verts.append(xy)
            codes.append(np.concatenate([[MplPath.MOVETO], np.full(len(xy) - 2, MplPath.LINETO), [MplPath.CLOSEPOLY]]))
    if not verts:
        return PathPatch(MplPath(np.zeros((1, 2)), [MplPath.MOVETO]), **kw)
    return PathPatch(MplPath(np.vstack(verts), np.concatenate(codes).astype(np.uint8)), **kw)


def _heading_arrow(ax, x: float, y: float, psi: float, length: float, color: str) -> None:
    ax.annotate("", xy=(x + length * math.cos(psi), y + length * math.sin(psi)), xytext=(x, y),
                arrowprops=dict(arrowstyle="-|>", color=color, lw=1.5), zorder=6)


def draw_terrain(ax, route_or_terrain, show: Iterable[str] = LAYERS, *, start_index: int | None = None,
                 label_waypoints: bool = True, corridor_cmap: str = "tab10") -> None:
    """Draw a terrain, or a route on its terrain, on ``ax`` (metres, equal aspect).

    Layers (``show``): ``map`` (a map terrain's occupancy grid as an image underneath: free
    white, occupied black, unknown grey; the obstacles are then drawn translucent over it);
    ``box``; ``obstacles`` (filled dark grey); ``inflated`` (light fill,
    dashed outline, needs a Route); ``corridors`` (thin coloured outlines, one per segment);
    ``path`` (the grid path, thin line); ``waypoints`` (dots, discs B(p̄_j, r_j), indices);
    ``starts`` (the route's start, or every start of a terrain, with heading arrows);
    ``goal`` (with its heading arrow). Layers that need a Route are skipped for a Terrain.
    """
    show = set(show)
    route = None if isinstance(route_or_terrain, Terrain) else route_or_terrain
    terrain: Terrain = route_or_terrain if route is None else route.terrain
    xmin, xmax, ymin, ymax = terrain.box
    span = max(xmax - xmin, ymax - ymin)
    arrow = 0.05 * span

    occupancy = getattr(terrain, "occupancy", None)
    on_map = occupancy is not None and "map" in show
    if on_map:
        grey = np.asarray(MAP_GREYS)[occupancy.state]
        ax.imshow(grey, cmap="gray", vmin=0.0, vmax=1.0, origin="lower", extent=occupancy.extent,
                  interpolation="nearest", zorder=0.5)
    if "box" in show:
        ax.plot([xmin, xmax, xmax, xmin, xmin], [ymin, ymin, ymax, ymax, ymin], color="k", lw=1.2, zorder=1)
    if route is not None and "inflated" in show:
        # with holes: around a map's free space the inflated walls are one region with a hole
        ax.add_patch(_region_patch(shapely.union_all(route.inflated), facecolor=INFLATED_COLOR,
                                   edgecolor="0.55", ls="--", lw=0.8, zorder=1.5, alpha=0.6 if on_map else 1.0))
    if "obstacles" in show and len(terrain.obstacles):
        # one collection for all obstacles: a map's hundreds of polygons draw in a blink
        if on_map:
            coll = PolyCollection(list(terrain.obstacles), closed=True, facecolor=(0.85, 0.3, 0.1, 0.45),
                                  edgecolor="none", zorder=2)
        else:
            coll = PolyCollection(list(terrain.obstacles), closed=True, facecolor=OBSTACLE_COLOR, edgecolor="k",
                                  lw=0.8, zorder=2)
        ax.add_collection(coll)
    if route is not None and "corridors" in show:
        colors = _colors(corridor_cmap, len(route.cells))
        for j, cell in enumerate(route.cells):
            ax.add_patch(MplPolygon(cell.vertices, closed=True, fill=False, edgecolor=colors[j], lw=0.8,
                                    alpha=0.9, zorder=3))
    if route is not None and "path" in show:
        ax.plot(route.path[:, 0], route.path[:, 1], color=PATH_COLOR, lw=0.8, zorder=4, label="grid path")
    if route is not None and "waypoints" in show:
        w = route.waypoints
        chain = np.vstack([route.start[None, :2], w])
        ax.plot(chain[:, 0], chain[:, 1], color=WAYPOINT_COLOR, lw=0.6, ls=":", zorder=4)
        for j, (p, r) in enumerate(zip(w, route.radii, strict=True)):
            ax.add_patch(Circle(p, r, facecolor=WAYPOINT_COLOR, alpha=0.15, edgecolor=WAYPOINT_COLOR, lw=0.6, zorder=4))
            if label_waypoints:
                ax.annotate(str(j + 1), p, xytext=(3, 3), textcoords="offset points", fontsize=7,
                            color=WAYPOINT_COLOR, zorder=7)
        ax.plot(w[:, 0], w[:, 1], "o", color=WAYPOINT_COLOR, ms=3, zorder=5, label="waypoints")
    if "starts" in show:
        starts = [route.start] if route is not None else list(terrain.starts)
        if route is None and start_index is not None:
            starts = [terrain.starts[start_index]]
        for s in starts:
            ax.plot(s[0], s[1], "s", color=START_COLOR, ms=5, zorder=6)
            _heading_arrow(ax, s[0], s[1], s[2], arrow, START_COLOR)
    if "goal" in show:
        g = terrain.goal
        ax.plot(g[0], g[1], "*", color=GOAL_COLOR, ms=9, zorder=6)
        _heading_arrow(ax, g[0], g[1], g[2], arrow, GOAL_COLOR)
    pad = 0.02 * span
    ax.set_xlim(xmin - pad, xmax + pad)
    ax.set_ylim(ymin - pad, ymax + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def _colors(cmap: str, n: int) -> list:
    from matplotlib import colormaps

    cm = colormaps[cmap]
    return [cm(j % cm.N) for j in range(max(n, 1))]


# ----------------------------------------------------------------------------- command
def check_output_file(out, suffixes: tuple[str, ...], what: str) -> Path:
    """Validate an output file path (``--out``): one of ``suffixes``, an existing writable
    parent folder, not a folder; ``what`` names the expected kind in messages (".png")."""
    p = Path(out)
    if p.suffix.lower() not in suffixes:
        raise ConfigError(p, "--out", f"expected a {what} file name")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise ConfigError(p, "--out", f"folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(p, "--out", f"folder {parent} is not writable")
    if p.is_dir():
        raise ConfigError(p, "--out", f"is a folder, expected a {what} file name")
    return p


def check_png_path(out) -> Path:
    """Validate a PNG output path: suffix .png, existing writable parent folder, not a folder."""
    return check_output_file(out, (".png",), ".png")


def save_figure_atomic(fig: Figure, out: Path, dpi: int = 120) -> None:
    """Write ``fig`` as PNG to a temporary file beside ``out``, then rename it (atomic)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{out.stem}-", suffix=".png", dir=out.parent if str(out.parent) else ".")
    try:
        with os.fdopen(fd, "wb") as fh:
            fig.savefig(fh, format="png", dpi=dpi)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; give the usual permissions
        os.replace(tmp, out)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def format_route_table(routes) -> str:
    """The waypoint table of the routes (Table I's data), as fixed-width text."""
    lines = [f"{'start':>5} {'wp':>3} {'x_m':>8} {'y_m':>8} {'radius_m':>8} {'phi_m':>8}"]
    for r in routes:
        for j, (w, rad, ph) in enumerate(zip(r.waypoints, r.radii, r.waypoint_phi, strict=True)):
            lines.append(f"{r.start_index:>5d} {j + 1:>3d} {w[0]:8.3f} {w[1]:8.3f} {rad:8.3f} {ph:8.3f}")
    lines.append("")
    for r in routes:
        s = r.start
        lines.append(f"start {r.start_index} ({s[0]:g}, {s[1]:g}, {s[2]:.3f}): {r.n_waypoints} waypoints, "
                     f"path length {r.path_length:.3f} m, phi(start) {r.path_phi[0]:.3f} m, {len(r.cells)} corridors")
    return "\n".join(lines)


def terrain_command(ref: str, vehicle_ref: str, out) -> int:
    """``neuroplan terrain``: routes of every start, the waypoint table on stdout, optional PNG.

    Bad input (terrain, vehicle, output path, start/goal in an inflated obstacle, no path)
    raises ConfigError before anything is written. Returns the exit code 0.
    """
    from ..vehicles import make_vehicle
    from ..world.gridpath import plan_routes

    terrain = load_terrain(ref, base_dir=Path.cwd(), key="terrain")
    spec = load_vehicle(vehicle_ref, base_dir=Path.cwd(), key="--vehicle")
    out_path = check_png_path(out) if out is not None else None
    vehicle = make_vehicle(spec)
    geom = load_defaults()["geometry"]
    routes = plan_routes(terrain, vehicle, geom)
    r0 = routes[0]
    print(f"terrain {terrain.name} ({terrain.source}), vehicle {spec.name}: clearance c = {r0.clearance:.3f} m, "
          f"inflation e = {r0.e:.3f} m, smoothing margin m_s = {r0.smoothing_margin:.4f} m, "
          f"corridor margin {r0.corridor_margin:.4f} m")
    print(format_route_table(routes))
    if out_path is not None:
        n = len(routes)
        xmin, xmax, ymin, ymax = terrain.box
        w = 5.0
        h = w * (ymax - ymin) / (xmax - xmin)
        fig = Figure(figsize=(w * n, h + 0.8), layout="constrained")
        axes = fig.subplots(1, n, squeeze=False)[0]
        for ax, r in zip(axes, routes, strict=True):
            draw_terrain(ax, r)
            ax.set_title(f"start {r.start_index}: {r.n_waypoints} waypoints, path {r.path_length:.2f} m", fontsize=9)
        fig.suptitle(f"terrain {terrain.name}, vehicle {spec.name} (e = {r0.e:.3f} m, c = {r0.clearance:.2f} m)")
        save_figure_atomic(fig, out_path, dpi=120)
        print(f"wrote {out_path}")
    return 0
