"""Ant-maze maps (D4RL antmaze-v2 layouts), cell geometry, and a breadth-first waypoint planner.

Map legend: `#` wall, `.` free, `R` reset cell, `G` evaluation goal cell. Cell (row, col) has its
centre at `x = 4 col - 4`, `y = 4 row - 4` (D4RL's layout), so the reset cell R = (1, 1) sits at the
origin, and walls are 4 x 4 x 2 m boxes.
"""

from __future__ import annotations

import collections
import dataclasses

import numpy as np

CELL_SIZE = 4.0
WALL_HALF_HEIGHT = 1.0

_MAPS = {
    "umaze": ["#####", "#R..#", "###.#", "#G..#", "#####"],
    "medium": [
        "########",
        "#R.##..#",
        "#..#...#",
        "##...###",
        "#..#...#",
        "#.#..#.#",
        "#...#.G#",
        "########",
    ],
    "large": [
        "############",
        "#R...#.....#",
        "#.##.#.#.#.#",
        "#......#...#",
        "#.####.###.#",
        "#..#.#.....#",
        "##.#.#.#.###",
        "#..#...#.G.#",
        "############",
    ],
}

# Hand-picked goal cells of D4RL's "play" datasets, as (x, y) cell centres (Fu et al. 2020).
# Medium's (20, 4), read as (x, y), is a wall cell under x = 4 col - 4, y = 4 row - 4 (row 2,
# col 6); its transpose (4, 20) is free and is what we use. tests/test_ant_maze.py checks that
# every play goal is a free cell.
_PLAY_GOALS_XY = {
    "umaze": [(0.0, 8.0)],
    "medium": [(4.0, 20.0), (0.0, 16.0), (16.0, 20.0)],
    "large": [
        (20.0, 0.0),
        (16.0, 8.0),
        (36.0, 8.0),
        (4.0, 16.0),
        (12.0, 24.0),
        (20.0, 24.0),
        (32.0, 24.0),
    ],
}

MAZE_NAMES = tuple(_MAPS)


@dataclasses.dataclass(frozen=True)
class Maze:
    name: str
    rows: tuple[str, ...]

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.rows), len(self.rows[0])

    @property
    def walls(self) -> np.ndarray:
        """(n_rows, n_cols) bool, True at wall cells."""
        return np.array([[c == "#" for c in row] for row in self.rows])

    def cells_of(self, char: str) -> list[tuple[int, int]]:
        return [(r, c) for r, row in enumerate(self.rows) for c, ch in enumerate(row) if ch == char]

    @property
    def free_cells(self) -> np.ndarray:
        """(n_free, 2) int array of (row, col) of every non-wall cell, row-major."""
        return np.array(
            [(r, c) for r, row in enumerate(self.rows) for c, ch in enumerate(row) if ch != "#"]
        )

    @property
    def reset_cell(self) -> tuple[int, int]:
        return self.cells_of("R")[0]

    @property
    def goal_cell(self) -> tuple[int, int]:
        return self.cells_of("G")[0]

    @property
    def play_goal_cells(self) -> np.ndarray:
        return np.array([xy_to_cell(np.array(xy)) for xy in _PLAY_GOALS_XY[self.name]])

    def wall_cells(self, touchable_only: bool = False) -> list[tuple[int, int]]:
        """Wall cells; with `touchable_only`, only those sharing an edge with a free cell (the
        others can never be reached, so they need no collision test)."""
        walls = self.walls
        n_rows, n_cols = walls.shape
        out = []
        for r in range(n_rows):
            for c in range(n_cols):
                if not walls[r, c]:
                    continue
                if touchable_only:
                    nbrs = [(r + dr, c + dc) for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1))]
                    if not any(
                        0 <= rr < n_rows and 0 <= cc < n_cols and not walls[rr, cc]
                        for rr, cc in nbrs
                    ):
                        continue
                out.append((r, c))
        return out


def get_maze(name: str) -> Maze:
    if name not in _MAPS:
        raise ValueError(f"unknown maze {name!r}; valid: {list(MAZE_NAMES)}")
    return Maze(name, tuple(_MAPS[name]))


def cell_to_xy(cell) -> np.ndarray:
    """(…, 2) (row, col) -> (…, 2) (x, y) of the cell centre."""
    cell = np.asarray(cell, dtype=np.float64)
    return np.stack([CELL_SIZE * cell[..., 1] - 4.0, CELL_SIZE * cell[..., 0] - 4.0], axis=-1)


def xy_to_cell(xy) -> np.ndarray:
    """(…, 2) (x, y) -> (…, 2) int (row, col) of the cell that contains the point."""
    xy = np.asarray(xy, dtype=np.float64)
    col = np.floor((xy[..., 0] + 4.0 + CELL_SIZE / 2) / CELL_SIZE)
    row = np.floor((xy[..., 1] + 4.0 + CELL_SIZE / 2) / CELL_SIZE)
    return np.stack([row, col], axis=-1).astype(np.int32)


def bfs_distances(maze: Maze, goal_cell: tuple[int, int]) -> np.ndarray:
    """Grid steps from every cell to `goal_cell` through free cells (4-connected); -1 where
    unreachable or a wall."""
    walls = maze.walls
    dist = -np.ones(walls.shape, dtype=np.int32)
    if walls[goal_cell]:
        raise ValueError(f"goal cell {goal_cell} of maze {maze.name!r} is a wall")
    dist[goal_cell] = 0
    queue = collections.deque([goal_cell])
    while queue:
        r, c = queue.popleft()
        for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            rr, cc = r + dr, c + dc
            if 0 <= rr < walls.shape[0] and 0 <= cc < walls.shape[1]:
                if not walls[rr, cc] and dist[rr, cc] < 0:
                    dist[rr, cc] = dist[r, c] + 1
                    queue.append((rr, cc))
    return dist


def next_cell_table(maze: Maze) -> np.ndarray:
    """(R, C, R, C, 2) int table: `table[goal_r, goal_c, r, c]` is the neighbouring cell one BFS
    step closer to the goal from (r, c) (the goal cell maps to itself). Precomputed for every
    goal so a jitted controller can look up waypoints for a goal drawn inside the program."""
    n_rows, n_cols = maze.shape
    table = np.zeros((n_rows, n_cols, n_rows, n_cols, 2), dtype=np.int32)
    walls = maze.walls
    for gr, gc in maze.free_cells:
        dist = bfs_distances(maze, (int(gr), int(gc)))
        for r in range(n_rows):
            for c in range(n_cols):
                best = (r, c)
                if dist[r, c] > 0:
                    for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                        rr, cc = r + dr, c + dc
                        if 0 <= rr < n_rows and 0 <= cc < n_cols and not walls[rr, cc]:
                            if dist[rr, cc] == dist[r, c] - 1:
                                best = (rr, cc)
                                break
                table[gr, gc, r, c] = best
    return table
