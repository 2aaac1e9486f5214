"""``python -m errorlab.image``: the D_pixel characterisation and the speed."""

from __future__ import annotations

import time

from .characterise import bench_locate, characterise_d_pixel, markdown_table
from .detect import REFERENCES


def main(argv=None) -> int:
    """``python -m errorlab.image``: print the D_pixel characterisation and the speed."""
    import argparse

    import jax

    jax.config.update("jax_enable_x64", True)
    p = argparse.ArgumentParser(prog="python -m errorlab.image", description=main.__doc__)
    p.add_argument("--noise", default="0,0.02,0.05,0.1,0.2",
                   help="comma-separated noise SDs (default 0,0.02,0.05,0.1,0.2)")
    p.add_argument("--n-images", type=int, default=40)
    p.add_argument("--size-px", type=int, default=1024)
    p.add_argument("--reference", choices=REFERENCES, default="fundus")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--bench-size-px", type=int, default=2000)
    args = p.parse_args(argv)
    noise = [float(v) for v in args.noise.split(",")]
    t0 = time.perf_counter()
    df = characterise_d_pixel(noise, n_images=args.n_images, size_px=args.size_px,
                              seed=args.seed, reference=args.reference)
    print(f"D_pixel characterisation ({args.reference}, {args.n_images} images of "
          f"{args.size_px} px per noise level, seed {args.seed}; "
          f"{time.perf_counter() - t0:.0f} s)\n")
    print(markdown_table(df))
    b = bench_locate(args.bench_size_px, repeats=5, reference=args.reference)
    print(f"\nspeed: {b['size_px']} x {b['size_px']} px {args.reference} image: "
          f"detect {b['detect_s'] * 1e3:.0f} ms + locate {b['locate_s'] * 1e3:.1f} ms = "
          f"{b['seconds_per_image']:.3f} s per image (median of {b['repeats']})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
