"""Command line: `capjax run SCENE.toml`, `capjax info SCENE.toml`."""

from __future__ import annotations

import argparse
import sys


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="capjax", description="Axisymmetric boundary-integral capsule simulator")
    sub = parser.add_subparsers(dest="command", required=True)
    p_run = sub.add_parser("run", help="integrate a scene; writes OUT/NAME.nc and OUT/NAME.png")
    p_run.add_argument("scene", help="scene file (TOML)")
    p_run.add_argument("-o", "--out", default="out", help="output folder (default: out)")
    p_run.add_argument("--no-figure", action="store_true", help="skip the figure")
    p_run.add_argument("--progress", action="store_true", help="show a progress bar")
    p_run.add_argument("--n", type=int, default=None, help="override the scene's number of intervals")
    p_info = sub.add_parser("info", help="print the resolved scene")
    p_info.add_argument("scene")
    args = parser.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    from .scene import Scene

    try:
        scene = Scene.from_toml(args.scene)
        if getattr(args, "n", None):
            import dataclasses

            scene = dataclasses.replace(scene, n=args.n)
    except (ValueError, OSError) as e:
        print(f"capjax: error: {e}", file=sys.stderr)
        return 2
    if args.command == "info":
        for k, v in scene.as_dict().items():
            print(f"{k:18s} {v}")
        return 0
    from .run import run_scene
    from .io.netcdf import write
    from pathlib import Path

    traj, ds = run_scene(scene, progress=args.progress)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    nc = out / f"{scene.name}.nc"
    write(ds, nc)
    print(f"status: {ds.attrs['status']} -- {ds.attrs['diagnosis']}")
    print(f"t_final = {ds.attrs['t_final']:.4g}, steps = {ds.attrs['num_steps']}, wall = {ds.attrs['wall_time_s']:.1f} s")
    last = ds.isel(time=-1)
    print(f"D = {float(last.deformation):.5f}, area change = {float(last.area_change_percent):.3f} %, "
          f"volume drift = {float(last.volume_drift):.2e}, error estimate = {ds.attrs['error_estimate_spectral_tail']:.1e}")
    print(f"wrote {nc}")
    if not args.no_figure:
        from .io.figures import plot_result

        png = out / f"{scene.name}.png"
        plot_result(ds, png, title=f"{scene.name}: {ds.attrs['status']}")
        print(f"wrote {png}")
    ok = ds.attrs["status"] in ("steady_state", "end_time")
    return 0 if ok else 3


if __name__ == "__main__":
    sys.exit(main())
