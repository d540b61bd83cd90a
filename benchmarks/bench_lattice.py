"""Time building hexagonal lattices with bonds and the filter matrix.

Run: .venv/bin/python benchmarks/bench_lattice.py [--sizes 90x30 1000x1000]
"""
import argparse
import time

from deto_newton.lattice import build_lattice


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sizes", nargs="+", default=["90x30", "300x100", "1000x1000"])
    parser.add_argument("--r-min", type=float, default=1.1)
    args = parser.parse_args()
    print(f"{'nelx x nely':>12} {'particles':>10} {'bonds':>10} {'lattice s':>10} {'filter H s':>11}")
    for size in args.sizes:
        nelx, nely = (int(v) for v in size.split("x"))
        t0 = time.perf_counter()
        lat = build_lattice(nelx, nely)
        t1 = time.perf_counter()
        lat.filter_matrix(args.r_min)
        t2 = time.perf_counter()
        print(f"{size:>12} {lat.n_particles:>10} {lat.n_bonds:>10} {t1 - t0:>10.2f} {t2 - t1:>11.2f}")


if __name__ == "__main__":
    main()
