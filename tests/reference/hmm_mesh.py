"""Mesh a heightfield with pydelatin, the Python build of Michael Fogleman's hmm (its C++
triangulator, unchanged), and print the triangle count, time and largest error per bound as
JSON, for `make bench` to set beside VANSPR's mesher in the same run.

Usage: hmm_mesh.py HEIGHTS.f32 WIDTH HEIGHT REPETITIONS BOUND [BOUND ...]

HEIGHTS.f32 holds WIDTH x HEIGHT little-endian float32 heights, row-major. The time is the
median of REPETITIONS constructions of `Delatin`, which runs the whole triangulation. Each
bound's mesh is written beside the heights, for the caller to verify at every post:
HEIGHTS.f32.K.vertices (float32 column, row, height; row 0 first, as in HEIGHTS) and
HEIGHTS.f32.K.triangles (uint32 triples), K the bound's position.
"""

import json
import statistics
import sys
import time

import numpy as np
from pydelatin import Delatin


def main() -> int:
    path, width, height, repetitions = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
    bounds = [float(b) for b in sys.argv[5:]]
    heights = np.fromfile(path, dtype="<f4").reshape(height, width)
    results = []
    for bound in bounds:
        times = []
        for _ in range(repetitions):
            started = time.perf_counter()
            mesh = Delatin(heights, max_error=bound)
            times.append(time.perf_counter() - started)
        vertices = mesh.vertices.astype("<f4")
        # hmm numbers rows from the bottom; back to the heights' own rows.
        vertices[:, 1] = (height - 1) - vertices[:, 1]
        vertices.tofile(f"{path}.{len(results)}.vertices")
        mesh.triangles.astype("<u4").tofile(f"{path}.{len(results)}.triangles")
        results.append(
            {
                "bound_m": bound,
                "triangles": int(len(mesh.triangles)),
                "time_s": statistics.median(times),
                "max_error_m": float(mesh.error),
            }
        )
    json.dump(results, sys.stdout)
    return 0


if __name__ == "__main__":
    sys.exit(main())
