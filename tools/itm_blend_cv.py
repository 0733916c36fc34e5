"""Choose the learned/classical ITM blend weight by cross-validation on the training maps.

The learned model has seen every training map, so a blend weight picked on them would favour it,
and picking it on the held-out maps would tune to the test. Instead, one model per fold is trained
with that fold's real training maps left out (``FOLDS``; the shipped model's recipe with a fixed
step count), and each scores the maps it never saw:

    python tools/train_itm.py --steps 1000 --samples 1200 --data-minutes 30 --seed 0 \
        --exclude <fold k maps> --out /tmp/cv5/fold<k>.onnx --card /tmp/cv5/f<k>.md   (k = 1 … 5)
    python tools/itm_blend_cv.py --models /tmp/cv5/fold1.onnx … /tmp/cv5/fold5.onnx --json bench/results/itm_blend_cv.json

For each weight w the blend is the pixelwise ``learned^w · classical^(1−w)`` (identical outside
the saturated pixels, where both are inverse sRGB); the score is the median diffuse si-RMSE plus
the median shadow-share error over the 10 out-of-fold maps (the criterion the classical operator
was calibrated by). Prints one table; the chosen w goes into lighting/itm/api.py BLEND_WEIGHT.
``--folds 2`` uses ``FOLDS_2`` (two halves) instead: models on 5 maps each, weaker than the
shipped one on 10, so that estimate leans towards the classical side.
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

FOLDS = [["StageEnvLatLong.exr", "sky.hdr"], ["studio_small_03_1k.hdr", "kiara_1_dawn_1k.hdr"],
         ["lab.hdr", "sunset.hdr"], ["adams_place_bridge_1k.hdr", "dikhololo_night_1k.hdr"],
         ["esplanade.hdr", "venice_sunset_1k.hdr"]]
FOLDS_2 = [["StageEnvLatLong.exr", "studio_small_03_1k.hdr", "sky.hdr", "adams_place_bridge_1k.hdr",
            "sunset.hdr"],
           ["lab.hdr", "esplanade.hdr", "kiara_1_dawn_1k.hdr", "dikhololo_night_1k.hdr",
            "venice_sunset_1k.hdr"]]
WEIGHTS = (0.0, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)


def _bench():
    spec = importlib.util.spec_from_file_location("bench_lighting", ROOT / "bench" / "lighting.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", nargs="+", type=Path, required=True, metavar="ONNX",
                    help="one model per fold, in fold order (each trained without its fold's maps)")
    ap.add_argument("--folds", type=int, choices=(2, 5), default=5)
    ap.add_argument("--json", type=Path, default=None, help="also write the table as JSON")
    args = ap.parse_args(argv)

    from panocomp.engine.io import read_hdr_image
    from panocomp.lighting.hdr_metrics import lighting_errors
    from panocomp.lighting.itm.api import geometric_blend
    from panocomp.lighting.itm.classical import classical_itm
    from panocomp.lighting.itm.learned import learned_itm

    folds = FOLDS if args.folds == 5 else FOLDS_2
    if len(args.models) != len(folds):
        ap.error(f"give {len(folds)} models, one per fold")
    lb = _bench()
    rows = []
    for model, fold in zip(args.models, folds):
        for name in fold:
            gt = read_hdr_image(lb.HDR_DIR / name)
            ldr = lb.make_ldr(gt)
            lrn, cls = learned_itm(ldr, model), classical_itm(ldr)
            for w in WEIGHTS:
                e = lighting_errors(geometric_blend(lrn, cls, w), gt)
                rows.append({"map": name, "w": w, "diffuse": e["diffuse_si_rmse"],
                             "share": e["shadow_share_error"]})
            print(name, " ".join(f"{r['w']:.2f}:{r['diffuse']:.3f}/{r['share']:.3f}"
                                 for r in rows[-len(WEIGHTS):]), flush=True)
    table = []
    for w in WEIGHTS:
        sel = [r for r in rows if r["w"] == w]
        d, s = float(np.median([r["diffuse"] for r in sel])), float(np.median([r["share"] for r in sel]))
        table.append({"w": w, "diffuse_median": d, "share_median": s, "score": d + s})
    best = min(table, key=lambda t: t["score"])
    print("\n| w (learned) | diffuse median | shadow-share median | score |\n|---|---|---|---|")
    for t in table:
        mark = " **best**" if t is best else ""
        print(f"| {t['w']:.2f}{mark} | {t['diffuse_median']:.3f} | {t['share_median']:.3f} | {t['score']:.3f} |")
    if args.json:
        sys.path.append(str(ROOT / "bench"))
        from common import machine

        args.json.write_text(json.dumps({"machine": machine(), "folds": folds, "rows": rows, "table": table,
                                         "best_w": best["w"]}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
