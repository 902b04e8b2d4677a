"""Benchmark of the synthetic renderer: 6 cameras, 640x480, the default 18-cone body.

Per frame (all 6 cameras): exact ray casting with the projected-box broad phase (labels, depth,
shaded image), against the baseline of casting every pixel against every cone (no broad phase),
measured in the same run; then the rest of a synthetic take's frame: supersampled shading,
compositing over the background (gain, noise), PNG encoding, and the whole
``write_synthetic_take`` per frame; and the realistic body (``tracker.synth.mesh``: a shipped
13,718-vertex mesh, z-buffer at 3 x 3 samples a pixel) on the same cameras, against the cones'
renderer. Prints the machine, the settings and the median of several runs over random poses
(the mesh: over frames of its motion).

Run: ``python bench/bench_render.py [--repeats 7] [--poses 5]``
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import tempfile
import time

import cv2
import numpy as np

from tracker.body import Body
from tracker.body.cone import ray_cone_hits
from tracker.camera.rig import Rig
from tracker.synth import PosedCones, Scene, SynthOptions, render_cones, write_synthetic_take
from tracker.synth.mesh import load_mesh_motion, render_mesh
from tracker.synth.mesh_take import centred_mesh, shipped_mesh

WIDTH, HEIGHT = 640, 480
N_CAMERAS = 6


def brute_force(cones: PosedCones, camera) -> tuple[np.ndarray, np.ndarray]:
    """Labels and depth with every pixel cast against every cone: the baseline."""
    rays = camera.pixel_rays_world().reshape(-1, 3)
    depth = np.full(len(rays), np.inf)
    labels = np.full(len(rays), -1, np.int16)
    for c in range(len(cones)):
        o = np.broadcast_to((camera.center - cones.t[c]) @ cones.R[c], rays.shape)
        s = ray_cone_hits(o, rays @ cones.R[c], cones.params.take(np.full(len(rays), c)))
        nearer = s < depth
        depth[nearer], labels[nearer] = s[nearer], c
    return labels.reshape(HEIGHT, WIDTH), depth.reshape(HEIGHT, WIDTH)


def timed(fn, repeats: int) -> float:
    """Median wall time of fn() over ``repeats`` runs, milliseconds."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(1e3 * (time.perf_counter() - t0))
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7, help="runs per pose (median)")
    parser.add_argument("--poses", type=int, default=5, help="random poses")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    body = Body.from_urdf()
    rig = Rig.ring(N_CAMERAS, (WIDTH, HEIGHT))
    rng = np.random.default_rng(args.seed)
    poses = [body.random_configuration(rng, 0.4) for _ in range(args.poses)]
    for cam in rig:
        cam.pixel_rays_world()  # cached per camera: not part of a frame's cost
    scene = Scene(rig, SynthOptions(clutter=4, illumination=0.1, noise_sigma=2.0))

    rows: dict[str, list[float]] = {}

    def add(name: str, ms: float) -> None:
        rows.setdefault(name, []).append(ms)

    body_px = []
    for q in poses:
        cones = PosedCones.of(body, q)
        renders = [render_cones(cones, cam) for cam in rig]
        body_px.append(np.mean([r.mask.sum() for r in renders]))
        for r, cam in zip(renders, rig, strict=True):  # the baseline agrees exactly
            labels, depth = brute_force(cones, cam)
            assert np.array_equal(labels, r.labels) and np.array_equal(depth.astype(np.float32), r.depth)
        add("posing the cones (Pinocchio FK)", timed(lambda q=q: PosedCones.of(body, q), args.repeats))
        add(
            "render, broad phase (labels+depth+shading)",
            timed(lambda c=cones: [render_cones(c, cam) for cam in rig], args.repeats),
        )
        add(
            "baseline: every pixel x every cone (labels+depth)",
            timed(lambda c=cones: [brute_force(c, cam) for cam in rig], max(1, args.repeats // 3)),
        )
        add(
            "render, supersample 2 (anti-aliased shading)",
            timed(lambda c=cones: [render_cones(c, cam, supersample=2) for cam in rig], args.repeats),
        )
        add(
            "compose (background, gain, noise) -> uint8",
            timed(lambda rs=renders: [scene.compose(j, 0, r) for j, r in enumerate(rs)], args.repeats),
        )
        frames = [scene.compose(j, 0, r) for j, r in enumerate(renders)]
        add("PNG encode (image + mask)", timed(lambda f=frames, rs=renders: [
            (cv2.imencode(".png", im), cv2.imencode(".png", np.where(r.mask, 255, 0).astype(np.uint8)))
            for im, r in zip(f, rs, strict=True)], args.repeats))  # fmt: skip

    mesh = centred_mesh(load_mesh_motion(shipped_mesh("walk_female_shirt")))
    render_mesh(mesh, 0, rig[0])  # compiled once (cached on disk): not part of a frame's cost
    for f in np.linspace(0, mesh.n_frames - 1, args.poses).astype(int):
        add("mesh: vertex normals (once per frame)", timed(lambda f=f: mesh.vertex_normals(f), args.repeats))
        n = mesh.vertex_normals(f)
        add("mesh: render, 3x3 samples (labels+depth+shading)",
            timed(lambda f=f, n=n: [render_mesh(mesh, f, cam, normals=n) for cam in rig], args.repeats))  # fmt: skip

    n_take = 10
    qs = np.array([poses[i % len(poses)] for i in range(n_take)])
    with tempfile.TemporaryDirectory() as tmp:
        opts = SynthOptions(clutter=4, illumination=0.1, background_frames=0)
        t0 = time.perf_counter()
        write_synthetic_take(os.path.join(tmp, "take"), body, qs, rig, rate=30.0, options=opts)
        take_ms = 1e3 * (time.perf_counter() - t0) / n_take

    print(__doc__.splitlines()[0])
    print(
        f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} CPUs, "
        f"{platform.system()} {platform.release()}; Python {platform.python_version()}, "
        f"NumPy {np.__version__}, OpenCV {cv2.__version__}"
    )
    print(
        f"settings: {N_CAMERAS} cameras (Rig.ring) at {WIDTH}x{HEIGHT}, {len(body.cones)} cones, "
        f"{args.poses} random poses (spread 0.4, seed {args.seed}), median of {args.repeats} runs each; "
        f"body covers {np.mean(body_px):.0f} px per camera on average"
    )
    print()
    print(f"{'stage (per frame, all 6 cameras)':<52} {'median ms':>10} {'per camera':>11}")
    for name, values in rows.items():
        ms = statistics.median(values)
        print(f"{name:<52} {ms:10.1f} {ms / N_CAMERAS:11.1f}")
    print(
        f"{'write_synthetic_take, whole frame (10 frames)':<52} {take_ms:10.1f} {take_ms / N_CAMERAS:11.1f}"
    )
    broad = statistics.median(rows["render, broad phase (labels+depth+shading)"])
    base = statistics.median(rows["baseline: every pixel x every cone (labels+depth)"])
    print(f"\nbroad phase speed-up over the baseline: {base / broad:.1f}x (identical labels and depths)")
    mesh_ms = statistics.median(rows["mesh: render, 3x3 samples (labels+depth+shading)"])
    mesh_ms += statistics.median(rows["mesh: vertex normals (once per frame)"])
    print(
        f"mesh render / cone render (supersample 1): {mesh_ms / broad:.2f}x; "
        f"/ cone render supersample 2: {mesh_ms / statistics.median(rows['render, supersample 2 (anti-aliased shading)']):.2f}x"
    )


if __name__ == "__main__":
    main()
