"""Occupancy-grid map readers: ROS map_server YAML + image, MAPF benchmark .map and .scen, plain images.

Every reader returns an ``OccupancyGrid``: a boolean raster with row 0 at the TOP of the map (as in the
file), one cell size [m] and the world position of the map's bottom-left corner [m]. The world's y axis
points up, so a cell at (column c, row r) of an H-row grid covers, in metres,

    x in [ox + c * res, ox + (c + 1) * res],   y in [oy + (H - r - 1) * res, oy + (H - r) * res]

and its centre is ``cell_centre(grid, c, r)``. The same mapping is used for .map cells and .scen cell
coordinates (x = column, y = row from the top), so a scenario's start lands in the centre of its cell.

Errors are ``WorldError(file, where, problem)`` naming the file and the problem; nothing here prints.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml

from planner.errors import WorldError
from planner.validation import check_number, parse_number

#: Suffixes read as a ROS map_server description.
ROS_SUFFIXES = (".yaml", ".yml")
#: Suffixes read as a MAPF benchmark (movingai) grid.
MAPF_SUFFIXES = (".map",)
#: Suffixes read as a plain black-and-white image (dark = occupied).
IMAGE_SUFFIXES = (".png", ".pgm", ".bmp", ".jpg", ".jpeg", ".tif", ".tiff")
#: Every file name ending read as an occupancy-grid map (planner.load_world converts these instead of reading JSON).
MAP_SUFFIXES = ROS_SUFFIXES + MAPF_SUFFIXES + IMAGE_SUFFIXES

#: MAPF terrain characters: passable and blocked (movingai format; S swamp counts as passable, W water as blocked).
MAPF_FREE = frozenset(".GS")
MAPF_BLOCKED = frozenset("@OTW")

#: The integer columns of a .scen line after the bucket and the map name, as messages name them.
SCEN_INTEGER_COLUMNS = ("map width", "map height", "start x", "start y", "goal x", "goal y")

#: Plain images: a grey value [0, 255] below this is occupied.
IMAGE_THRESHOLD = 128

#: ROS map_server modes understood (ROS 1 and 2 map_server semantics).
ROS_MODES = ("trinary", "scale", "raw")


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """A map raster: occupied and unknown cells, row 0 at the top, placed in the world by origin and resolution."""

    occupied: np.ndarray
    """(rows, cols) bool: cells known to be blocked."""
    unknown: np.ndarray
    """(rows, cols) bool: cells neither free nor occupied (ROS maps only; all False elsewhere)."""
    resolution: float
    """Cell side [m]."""
    origin: tuple[float, float]
    """World position [m] of the bottom-left corner of the bottom-left cell."""
    source: str
    """The file read (used in messages)."""
    kind: str
    """'ros', 'mapf' or 'image'."""

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols)."""
        return (int(self.occupied.shape[0]), int(self.occupied.shape[1]))

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) [m] covered by the map."""
        rows, cols = self.shape
        ox, oy = self.origin
        return (ox, oy, ox + cols * self.resolution, oy + rows * self.resolution)

    def blocked(self, *, unknown_is_occupied: bool = True) -> np.ndarray:
        """(rows, cols) bool of cells a robot may not enter; unknown cells count as blocked by default."""
        return self.occupied | self.unknown if unknown_is_occupied else self.occupied.copy()


@dataclass(frozen=True)
class ScenarioAgent:
    """One line of a MAPF .scen file: start and goal cells as (column, row from the top)."""

    line: int
    """1-based line number in the file."""
    start: tuple[int, int]
    goal: tuple[int, int]
    optimal_length: float
    """The benchmark's optimal grid path length [cells] (octile, no corner cutting)."""


def cell_centre(grid: OccupancyGrid, col: float, row: float) -> tuple[float, float]:
    """World position [m] of the centre of cell (col, row), row 0 at the top.

    >>> g = OccupancyGrid(np.zeros((3, 4), bool), np.zeros((3, 4), bool), 1.0, (0.0, 0.0), "m", "mapf")
    >>> cell_centre(g, 0, 0), cell_centre(g, 3, 2)
    ((0.5, 2.5), (3.5, 0.5))
    """
    rows, _ = grid.shape
    ox, oy = grid.origin
    return (float(ox + (col + 0.5) * grid.resolution), float(oy + (rows - row - 0.5) * grid.resolution))


def read_grid(path: str | Path, *, resolution: float | None = None) -> OccupancyGrid:
    """Read any supported map file by its suffix; resolution [m per cell] applies to .map and images (default 1).

    A ROS YAML sets its own resolution, so passing one for it is an error (it would silently disagree).
    """
    source = str(path)
    suffix = Path(path).suffix.lower()
    resolution = check_number(resolution, where="resolution", source=source, minimum=0, exclusive_minimum=True,
                              allow_none=True)
    if suffix in ROS_SUFFIXES:
        if resolution is not None:
            raise WorldError(source, "resolution",
                             "a ROS map sets its own resolution in the YAML file; do not pass one")
        return read_ros_map(path)
    if suffix in MAPF_SUFFIXES:
        return read_mapf_map(path, resolution=1.0 if resolution is None else resolution)
    if suffix in IMAGE_SUFFIXES:
        return read_image_map(path, resolution=1.0 if resolution is None else resolution)
    allowed = ", ".join(ROS_SUFFIXES + MAPF_SUFFIXES + IMAGE_SUFFIXES)
    raise WorldError(source, "", f"unknown map format {suffix or '(no suffix)'!r} (expected one of {allowed})")


# ----------------------------------------------------------------------------------------------------------------
# MAPF benchmark (movingai) .map and .scen


def read_mapf_map(path: str | Path, *, resolution: float = 1.0) -> OccupancyGrid:
    """Parse a movingai .map: header 'type', 'height H', 'width W', 'map', then H rows of W characters."""
    source = str(path)
    lines = _read_lines(source)
    header: dict[str, str] = {}
    body_start = None
    for i, line in enumerate(lines):
        text = line.strip()
        if not text:
            continue
        if text.lower() == "map":
            body_start = i + 1
            break
        key, _, value = text.partition(" ")
        header[key.lower()] = value.strip()
        if i > 10:
            break
    if body_start is None:
        raise WorldError(source, "header",
                         "no 'map' line: not a MAPF benchmark .map file (type/height/width/map header)")
    size: list[int] = []
    for key in ("height", "width"):
        if key not in header:
            raise WorldError(source, f"header {key}", "missing")
        size.append(parse_number(header[key], where=f"header {key}", source=source, integer=True, minimum=1))
    height, width = size
    rows = [line.rstrip("\r\n") for line in lines[body_start:]]
    while rows and not rows[-1].strip():
        rows.pop()
    if len(rows) != height:
        raise WorldError(source, "map", f"the header says height {height} but {len(rows)} rows follow")
    occupied = np.zeros((height, width), dtype=bool)
    for r, row in enumerate(rows):
        where = f"line {body_start + r + 1}"
        if len(row) != width:
            raise WorldError(source, where, f"row {r} has {len(row)} cells, the header says width {width}")
        chars = np.frombuffer(row.encode("latin-1", errors="replace"), dtype=np.uint8)
        bad = set(row) - MAPF_FREE - MAPF_BLOCKED
        if bad:
            raise WorldError(source, where, f"unknown terrain character {sorted(bad)[0]!r} "
                                            "(free: . G S; blocked: @ O T W)")
        occupied[r] = np.isin(chars, np.frombuffer("".join(sorted(MAPF_BLOCKED)).encode(), dtype=np.uint8))
    return OccupancyGrid(occupied, np.zeros_like(occupied), float(resolution), (0.0, 0.0), source, "mapf")


def read_scenario(path: str | Path, grid: OccupancyGrid, *, agents: int | None = None) -> list[ScenarioAgent]:
    """The first ``agents`` lines (all when None) of a .scen file, checked against the map it must name.

    Columns (tab-separated): bucket, map file, map width, map height, start x, start y, goal x, goal y,
    optimal length; x is the column and y the row from the top. Raises WorldError when the scenario names
    another map, disagrees on the size, or puts an agent outside the map or on a blocked cell.
    """
    source = str(path)
    lines = _read_lines(source)
    map_name = Path(grid.source).name
    rows, cols = grid.shape
    blocked = grid.blocked()
    result: list[ScenarioAgent] = []
    for number, line in enumerate(lines, start=1):
        text = line.strip()
        if not text or text.lower().startswith("version"):
            continue
        if agents is not None and len(result) >= agents:
            break
        parts = text.split("\t") if "\t" in text else text.split()
        where = f"line {number}"
        if len(parts) != 9:
            raise WorldError(source, where, "expected 9 tab-separated fields (bucket, map, width, height, "
                                            f"sx, sy, gx, gy, length), got {len(parts)}")
        named = Path(parts[1].replace("\\", "/")).name
        if named != map_name:
            raise WorldError(source, where, f"the scenario is for map '{named}', not '{map_name}'")
        w, h, sx, sy, gx, gy = (parse_number(text, where=f"{where} {column}", source=source, integer=True)
                                for column, text in zip(SCEN_INTEGER_COLUMNS, parts[2:8]))
        optimal = parse_number(parts[8], where=f"{where} optimal length", source=source)
        if (w, h) != (cols, rows):
            raise WorldError(source, where, f"the scenario's map is {w} x {h} cells, the map is {cols} x {rows}")
        for key, (x, y) in (("start", (sx, sy)), ("goal", (gx, gy))):
            if not (0 <= x < cols and 0 <= y < rows):
                raise WorldError(source, f"{where} {key}", f"cell ({x}, {y}) is outside the {cols} x {rows} map")
            if blocked[y, x]:
                raise WorldError(source, f"{where} {key}", f"cell ({x}, {y}) is blocked in the map")
        result.append(ScenarioAgent(line=number, start=(sx, sy), goal=(gx, gy), optimal_length=optimal))
    if not result:
        raise WorldError(source, "", "no agents in the scenario file")
    if agents is not None and len(result) < agents:
        raise WorldError(source, "", f"asked for {agents} agents but the scenario holds only {len(result)}")
    return result


# ----------------------------------------------------------------------------------------------------------------
# ROS map_server YAML + image


def read_ros_map(path: str | Path) -> OccupancyGrid:
    """Parse a ROS map_server YAML and its image (path relative to the YAML's folder).

    A pixel's occupancy probability is p = (255 - v) / 255, or v / 255 with ``negate: 1``, where v is the grey
    value (the mean of the colour channels; alpha is ignored). p > occupied_thresh is occupied, p <
    free_thresh is free, anything between is unknown. In ``raw`` mode v itself is the occupancy in percent
    (v > 100 unknown) and is compared with the thresholds times 100. ``origin`` is [x, y, yaw] of the
    image's bottom-left corner; only yaw = 0 is supported (map_server's consumers ignore it too).
    """
    source = str(path)
    try:
        data = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise WorldError(source, "", "file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise WorldError(source, "", f"cannot read file: {exc}") from None
    except yaml.YAMLError as exc:
        raise WorldError(source, "", f"not valid YAML: {exc}".splitlines()[0]) from None
    if not isinstance(data, dict):
        raise WorldError(source, "", "a ROS map YAML must be a mapping with image, resolution, origin, "
                                     "occupied_thresh, free_thresh, negate")
    for key in ("image", "resolution", "origin", "occupied_thresh", "free_thresh"):
        if key not in data:
            raise WorldError(source, key, "missing")
    image_name = data["image"]
    if not isinstance(image_name, str) or not image_name:
        raise WorldError(source, "image", "must be a file name")
    resolution = check_number(data["resolution"], where="resolution", source=source, minimum=0,
                              exclusive_minimum=True)
    origin = data["origin"]
    if not isinstance(origin, list) or len(origin) not in (2, 3):
        raise WorldError(source, "origin", f"must be [x, y, yaw], got {origin!r}")
    ox, oy, *rest = (check_number(v, where=f"origin[{i}]", source=source) for i, v in enumerate(origin))
    if rest and abs(rest[0]) > 1e-12:
        raise WorldError(source, "origin[2]",
                         f"yaw {rest[0]:g} rad is not supported: rotate the image so the map is axis-aligned")
    occupied_thresh, free_thresh = (check_number(data[key], where=key, source=source, minimum=0, maximum=1)
                                    for key in ("occupied_thresh", "free_thresh"))
    if free_thresh > occupied_thresh:
        raise WorldError(source, "free_thresh",
                         f"must be <= occupied_thresh ({occupied_thresh:g}), got {free_thresh:g}")
    negate = data.get("negate", 0)
    if negate not in (0, 1, True, False):
        raise WorldError(source, "negate", f"must be 0 or 1, got {negate!r}")
    mode = data.get("mode", "trinary")
    if mode not in ROS_MODES:
        raise WorldError(source, "mode", f"must be one of {', '.join(ROS_MODES)}, got {mode!r}")

    image_path = Path(image_name) if Path(image_name).is_absolute() else Path(path).parent / image_name
    grey = _read_grey(source, image_path, where="image")
    value = grey.astype(np.float64)
    if mode == "raw":
        occupied = value > occupied_thresh * 100
        free = value < free_thresh * 100
        unknown = ~occupied & ~free | (value > 100)
        occupied &= ~unknown
    else:
        p = value / 255.0 if negate else (255.0 - value) / 255.0
        occupied = p > occupied_thresh
        free = p < free_thresh
        unknown = ~occupied & ~free
    return OccupancyGrid(occupied, unknown, resolution, (float(ox), float(oy)), source, "ros")


# ----------------------------------------------------------------------------------------------------------------
# Plain images


def read_image_map(path: str | Path, *, resolution: float = 1.0) -> OccupancyGrid:
    """A black-and-white image: a pixel darker than IMAGE_THRESHOLD (grey, mean of colour channels) is occupied."""
    if not Path(path).is_file():
        raise WorldError(str(path), "", "file not found")
    grey = _read_grey(str(path), Path(path), where="")
    occupied = grey < IMAGE_THRESHOLD
    return OccupancyGrid(occupied, np.zeros_like(occupied), float(resolution), (0.0, 0.0), str(path), "image")


# ----------------------------------------------------------------------------------------------------------------
# helpers


def _read_lines(source: str) -> list[str]:
    try:
        return Path(source).read_text(encoding="utf-8", errors="replace").splitlines()
    except FileNotFoundError:
        raise WorldError(source, "", "file not found") from None
    except OSError as exc:
        raise WorldError(source, "", f"cannot read file: {exc}") from None


def _read_grey(source: str, image_path: Path, *, where: str) -> np.ndarray:
    """The image as 8-bit grey values (colour averaged, alpha dropped, 16-bit scaled); raises WorldError."""
    if not image_path.is_file():
        raise WorldError(source, where, f"image file '{image_path}' not found")
    image = cv2.imread(str(image_path), cv2.IMREAD_UNCHANGED)
    if image is None or image.size == 0:
        raise WorldError(source, where, f"'{image_path}' is not an image OpenCV can read")
    if image.dtype == np.uint16:
        image = (image.astype(np.float64) / 257.0).round().astype(np.uint8)
    elif image.dtype != np.uint8:
        raise WorldError(source, where, f"'{image_path}': unsupported pixel type {image.dtype} (use 8- or 16-bit)")
    if image.ndim == 3:
        channels = image[:, :, :3] if image.shape[2] >= 3 else image[:, :, :1]
        image = np.rint(channels.astype(np.float64).mean(axis=2)).astype(np.uint8)
    return image

