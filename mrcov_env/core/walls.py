"""Map-file walls in the motion: a move that would enter a blocked cell stops just short of it.

Circular obstacles are continuous shapes that ``kernels.move`` clips against; a map file's walls
are cells, so each robot's move (the segment from its position before the step to its position
after it) is walked cell by cell (Amanatides and Woo's traversal) and cut where it first enters a
blocked cell. Robots are points, so no move passes between two blocked cells that share an edge.
"""

import math

from numba import njit


@njit(cache=True, nogil=True)
def wall_hit(x0, y0, dx, dy, walls):
    """Smallest t in [0, 1] at which ``(x0, y0) + t (dx, dy)`` enters a blocked cell of ``walls``
    (bool ``[ix, iy]``); 2.0 if it never does. The start's own cell is 0.0 if blocked."""
    width, height = walls.shape
    ix = min(int(math.floor(x0)), width - 1)
    iy = min(int(math.floor(y0)), height - 1)
    if walls[ix, iy]:
        return 0.0
    step_x = 1 if dx > 0.0 else -1
    step_y = 1 if dy > 0.0 else -1
    t_x = ((ix + (dx > 0.0)) - x0) / dx if dx != 0.0 else math.inf
    t_y = ((iy + (dy > 0.0)) - y0) / dy if dy != 0.0 else math.inf
    dt_x = abs(1.0 / dx) if dx != 0.0 else math.inf
    dt_y = abs(1.0 / dy) if dy != 0.0 else math.inf
    while True:
        if t_x < t_y:
            t = t_x
            ix += step_x
            t_x += dt_x
        else:
            t = t_y
            iy += step_y
            t_y += dt_y
        if t > 1.0 or not (0 <= ix < width and 0 <= iy < height):
            return 2.0
        if walls[ix, iy]:
            return t


@njit(cache=True, nogil=True)
def stop_at_walls(start, positions, walls, distance, blocked):
    """Cut each robot's move ``start[i] -> positions[i]`` where it first enters a blocked cell,
    1 um short of it; the distance moved shrinks in proportion and ``blocked[i]`` is set."""
    for i in range(start.shape[0]):
        x0, y0 = start[i, 0], start[i, 1]
        dx, dy = positions[i, 0] - x0, positions[i, 1] - y0
        t = wall_hit(x0, y0, dx, dy, walls)
        if t > 1.0:
            continue
        seg = math.sqrt(dx * dx + dy * dy)
        t = max(0.0, t - 1e-6 / seg) if seg > 0.0 else 0.0
        positions[i, 0] = x0 + t * dx
        positions[i, 1] = y0 + t * dy
        distance[i] *= t
        blocked[i] = True
