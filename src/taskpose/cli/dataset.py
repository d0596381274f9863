"""``taskpose dataset build | info | show``: the benchmark dataset."""
from __future__ import annotations

import json

from ._common import add_executor_args, executor_from_args


def register(subparsers) -> None:
    parser = subparsers.add_parser("dataset", help="build, summarise or view the benchmark dataset (BOP format)")
    sub = parser.add_subparsers(dest="dataset_command", metavar="SUBCOMMAND")
    sub.required = True

    b = sub.add_parser("build", help="generate the RGB-D test scenes, models, ground truth and task files")
    b.add_argument("-o", "--out", required=True, help="output folder (resumed if interrupted)")
    b.add_argument("--images-per-setting", type=int, default=50, metavar="K",
                   help="images per part and setting (single, multi, occ); default 50, the paper's")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--task-models", default=None, metavar="DIR",
                   help="folder of fitted task models <task>.npz (default: the ones shipped with taskpose)")
    b.add_argument("--parts", default=None, help="comma-separated part names (default: all four)")
    b.add_argument("--model-views", type=int, default=48, help="views fused into each point-cloud model")
    b.add_argument("--parts-version", type=int, default=None, metavar="V",
                   help="the parts' geometry (taskpose.parts.catalog: 1, or 2 with the one-sided features); "
                        "default: the catalog's DEFAULT_PART_VERSION")
    add_executor_args(b)
    b.set_defaults(func=run_build)

    i = sub.add_parser("info", help="counts, settings, visible fractions and tasks of a dataset")
    i.add_argument("root", help="dataset folder (any BOP dataset, or the authors' layout)")
    i.add_argument("--json", action="store_true", help="print JSON instead of text")
    i.set_defaults(func=run_info)

    s = sub.add_parser("show", help="an image with its ground-truth models overlaid")
    s.add_argument("root", help="dataset folder")
    s.add_argument("--scene", type=int, required=True)
    s.add_argument("--image", type=int, required=True)
    s.add_argument("-o", "--out", required=True, help="output image (.png or .jpg)")
    s.set_defaults(func=run_show)


def run_build(args) -> int:
    from ..dataset.build import build_dataset

    parts = [p.strip() for p in args.parts.split(",")] if args.parts else None
    with executor_from_args(args) as executor:
        info = build_dataset(args.out, images_per_setting=args.images_per_setting, seed=args.seed,
                             task_models=args.task_models, parts=parts, model_views=args.model_views,
                             executor=executor, parts_version=args.parts_version)
    print(f"dataset: {info['n_images']} images, {info['n_targets']} targets in {args.out}"
          f" (parts version {info.get('parts_version', 1)})"
          + (f" ({info['build_seconds']} s)" if "build_seconds" in info else ""))
    if info.get("provisional_task_models"):
        print("note: PROVISIONAL task models (synthetic success function): "
              + ", ".join(info["provisional_task_models"]))
    return 0


def run_info(args) -> int:
    from ..dataset import load_dataset
    from ..dataset.overview import format_summary, summarize

    summary = summarize(load_dataset(args.root))
    print(json.dumps(summary, indent=2) if args.json else format_summary(summary))
    return 0


def run_show(args) -> int:
    from ..dataset import load_dataset
    from ..dataset.images import write_image
    from ..dataset.overview import overlay_gt

    img = overlay_gt(load_dataset(args.root), args.scene, args.image)
    write_image(args.out, img)
    print(f"wrote {args.out}")
    return 0
