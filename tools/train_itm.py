"""Train the learned inverse-tone-mapping model and export it to resources/models/itm.onnx.

    .venv/bin/pip install torch==2.13.0 onnx          # training only; the product needs onnxruntime
    nice -n 10 .venv/bin/python tools/train_itm.py [--minutes 15] [--seed 0]

Reproducible: every random choice comes from ``numpy.random.default_rng(seed)`` / ``torch.manual_seed``
and one CPU thread; the only non-determinism left is the wall-clock training budget (``--minutes``
bounds the time; ``--steps`` fixes the number of steps instead, which is bit-reproducible).

Data (built here, nothing downloaded):
- the HDR maps in ../shared/assets/hdr except the fixed hold-out list ``HOLDOUT`` (never read);
- ``engine.synth.render_synthetic`` renders of a few small synthetic rooms (sun and lamp; seeds
  ``SYNTH_SEEDS``, disjoint from the benchmark's), their env/frame_*.exr ground-truth HDR maps;
- ``--procedural`` maps of tools/procedural_env.py (skies with a sun 0.3–10× the sky, clouds,
  horizons; rooms with windows and lamps), for variety in how strong the key light is.
With procedural maps, samples are drawn ``--procedural-share`` (40 %) from them and the rest 3:1
from the real maps and the renders; without, every map equally often.
Each sample: random rotation (``engine.geometry.rotate_equirect``: any yaw, small pitch/roll), mirror,
optional 2× downscale, auto exposure (median luminance → key ∈ [0.08, 0.45]), a camera curve (sRGB,
pure gamma 1.8–2.4, or the extended-Reinhard shoulder of engine/synth/tone.py with white 2–24 then
sRGB), clipping and 8-bit quantisation; then the features of ``lighting.itm.features`` at 128×64.
Yaw rolls and flips are re-applied per batch (exact on the sphere).
``--mix P``: a share P of the samples get a longitude wedge of another map (tried, not adopted).
Validation: 5 % of the samples, or with ``--val-maps K`` K whole real maps kept out of training, whose
loss picks the exported step (early stopping: long runs memorise the few training maps).

Model: a small U-Net on the 128×64 sphere (columns wrap at the seam) with a global-context branch;
it predicts log y ≥ 0, the radiance of the saturated part of each cell in clip units; the HDR is
``lin + soft_mask · (y − 1)`` (unsaturated pixels stay inverse sRGB). Loss: multi-scale
solid-angle-weighted log-L1 of the map (128, 32, 8 px wide) + scale-invariant error of diffuse
and glossy sphere renders + |shadow share error| (lighting/hdr_metrics.py definitions).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from datetime import date
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from itm_training_data import (DEFAULT_PROCEDURAL_SHARE, HDR_DIR, HOLDOUT, SYNTH_SEEDS,  # noqa: E402
                               add_procedural, build_dataset, load_maps, map_source, source_shares)
from panocomp.engine.colour import LUMA  # noqa: E402
from panocomp.engine.geometry import row_solid_angles  # noqa: E402
from panocomp.lighting.hdr_metrics import DEFAULT_VIEWS, sphere_kernels  # noqa: E402
from panocomp.lighting.itm import features as F  # noqa: E402

MODEL_PATH = ROOT / "resources" / "models" / "itm.onnx"
CARD_PATH = ROOT / "resources" / "models" / "ITM_MODEL_CARD.md"


# ----------------------------------------------------------------------------------------- model
def build_model(torch):
    nn = torch.nn
    Fn = torch.nn.functional

    def wrap(x):  # columns wrap at the seam; rows are zero-padded by the conv
        return torch.cat([x[..., -1:], x, x[..., :1]], dim=-1)

    class Conv(nn.Module):
        def __init__(self, cin, cout, stride=1):
            super().__init__()
            self.c = nn.Conv2d(cin, cout, 3, stride=stride, padding=(1, 0))
            self.stride = stride

        def forward(self, x):
            return Fn.leaky_relu(self.c(wrap(x)), 0.1)

    class Block(nn.Module):
        def __init__(self, cin, cout, stride=1):
            super().__init__()
            self.a = Conv(cin, cout, stride)
            self.b = Conv(cout, cout)

        def forward(self, x):
            return self.b(self.a(x))

    class UNet(nn.Module):
        def __init__(self, ch=(12, 24, 32, 48, 64)):
            super().__init__()
            self.e0 = Block(F.N_IN, ch[0])
            self.e1 = Block(ch[0], ch[1], 2)
            self.e2 = Block(ch[1], ch[2], 2)
            self.e3 = Block(ch[2], ch[3], 2)
            self.e4 = Block(ch[3], ch[4], 2)
            self.g = nn.Linear(ch[4], ch[4])
            self.d3 = Block(ch[4] * 2 + ch[3], ch[3])
            self.d2 = Block(ch[3] + ch[2], ch[2])
            self.d1 = Block(ch[2] + ch[1], ch[1])
            self.d0 = Block(ch[1] + ch[0], ch[0])
            self.head = nn.Conv2d(ch[0], 3, 1)

        def forward(self, x):
            x0 = self.e0(x)
            x1 = self.e1(x0)
            x2 = self.e2(x1)
            x3 = self.e3(x2)
            x4 = self.e4(x3)
            g = Fn.leaky_relu(self.g(x4.mean(dim=(2, 3))), 0.1)[:, :, None, None].expand_as(x4)
            up = lambda t, ref: Fn.interpolate(t, size=ref.shape[-2:], mode="bilinear", align_corners=False)
            y = self.d3(torch.cat([up(torch.cat([x4, g], 1), x3), x3], 1))
            y = self.d2(torch.cat([up(y, x2), x2], 1))
            y = self.d1(torch.cat([up(y, x1), x1], 1))
            y = self.d0(torch.cat([up(y, x0), x0], 1))
            z = self.head(y)
            # smooth clamp of log y to [0, MAX_LOG_GAIN]: a hard clamp has no gradient and can kill
            return Fn.softplus(z) - Fn.softplus(z - F.MAX_LOG_GAIN)

    return UNet()


class Loss:
    def __init__(self, torch, share_weight: float = 2.0):
        self.t = torch
        self.share_weight = share_weight
        h, w = F.MODEL_H, F.MODEL_W
        self.sa = torch.tensor(row_solid_angles(w, h)[:, None], dtype=torch.float32).expand(h, w).contiguous()
        kd, kg = sphere_kernels(64, 16, tuple(float(v) for v in DEFAULT_VIEWS), 64.0)
        self.kd = torch.tensor(kd)
        self.kg = torch.tensor(kg)
        lat = 0.5 * np.pi - np.pi * (np.arange(h) + 0.5) / h
        cos_up = np.repeat(np.maximum(np.sin(lat), 0.0)[:, None], w, 1)
        self.cos_up = torch.tensor(cos_up, dtype=torch.float32)
        self.upper = h // 2
        self.luma = torch.tensor(LUMA, dtype=torch.float32)

    def pool(self, img, k):
        t = self.t
        num = t.nn.functional.avg_pool2d(img * self.sa, k)
        den = t.nn.functional.avg_pool2d(self.sa[None, None], k)
        return num / den, den[0, 0] * k * k

    def share(self, img):
        t = self.t
        u = self.upper
        y = t.einsum("bchw,c->bhw", img[:, :, :u], self.luma).flatten(1)
        sa = self.sa[:u].flatten()
        contrib = y * (self.cos_up[:u].flatten() * sa)
        total = contrib.sum(1) + 1e-12
        order = t.argsort(y.detach(), dim=1, descending=True)
        sa_s = sa[order]
        c_s = t.gather(contrib, 1, order)
        before = t.cumsum(sa_s, 1) - sa_s
        budget = 0.005 * float(sa.sum())
        wgt = t.clamp((budget - before) / sa_s, 0.0, 1.0)
        return (wgt * c_s).sum(1) / total

    def __call__(self, pred, gt):
        t = self.t
        total = 0.0
        parts = {}
        for k in (1, 4, 16):
            p, sw = self.pool(pred, k)
            g, _ = self.pool(gt, k)
            l1 = (t.abs(t.log(p + 0.02) - t.log(g + 0.02)) * sw).sum((1, 2, 3)) / (3 * sw.sum())
            parts[f"log{k}"] = l1.mean()
            total = total + l1.mean()
            if k == 1:
                pass
        p2, _ = self.pool(pred, 2)
        g2, _ = self.pool(gt, 2)
        pe = p2.flatten(2).transpose(1, 2)   # (B, 2048, 3)
        ge = g2.flatten(2).transpose(1, 2)
        for name, ker, wgt in (("diff", self.kd, 1.0), ("gloss", self.kg, 0.3)):
            rp = t.matmul(ker, pe).flatten(1)
            rg = t.matmul(ker, ge).flatten(1)
            alpha = (rp * rg).sum(1) / ((rp * rp).sum(1) + 1e-12)
            err = t.sqrt(((alpha[:, None] * rp - rg) ** 2).mean(1) + 1e-12) / (rg.mean(1) + 1e-12)
            parts[name] = err.mean()
            total = total + wgt * err.mean()
        sh = t.abs(self.share(pred) - self.share(gt))
        parts["share"] = sh.mean()
        total = total + self.share_weight * sh.mean()
        return total, parts


def compose(torch, batch, logy):
    lin = batch[:, 0:3]
    m = batch[:, 3:4]
    return lin + m * (torch.exp(logy) - 1.0)


def to_inputs(torch, batch):
    enc = torch.clamp(batch[:, 0:3], 0.0, 1.0) ** (1.0 / 2.2)
    h, w = batch.shape[-2:]
    lat = 0.5 * np.pi - np.pi * (np.arange(h) + 0.5) / h
    latc = torch.tensor(np.sin(lat), dtype=torch.float32)[None, None, :, None].expand(batch.shape[0], 1, h, w)
    return torch.cat([enc, batch[:, 3:5], latc], 1)


# ------------------------------------------------------------------------------------------ main
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--minutes", type=float, default=15.0, help="training time budget (after the data)")
    ap.add_argument("--steps", type=int, default=0, help="fixed number of steps (overrides --minutes)")
    ap.add_argument("--samples", type=int, default=1600)
    ap.add_argument("--data-minutes", type=float, default=4.0)
    ap.add_argument("--batch", type=int, default=12)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-synth", action="store_true")
    ap.add_argument("--procedural-share", type=float, default=DEFAULT_PROCEDURAL_SHARE,
                    help="share of the samples drawn from the procedural maps (the rest 3:1 real:renders)")
    ap.add_argument("--procedural", type=int, default=0,
                    help="procedural HDR maps to add (tools/procedural_env.py); 0 = none (the shipped model)")
    ap.add_argument("--cache", type=Path, default=None, help="NPZ to keep/reuse the built samples")
    ap.add_argument("--share-weight", type=float, default=2.0, help="weight of the shadow-share loss term")
    ap.add_argument("--init", type=Path, default=None, metavar="ONNX",
                    help="warm start: initial weights from an ONNX model exported by this script")
    ap.add_argument("--mix", type=float, default=0.0, metavar="P",
                    help="share of samples with a longitude wedge from another map (0 = the shipped model)")
    ap.add_argument("--val-maps", type=int, default=0, metavar="K",
                    help="early stopping: hold K real training maps out as validation maps and export the "
                         "step with the lowest loss on them (0: validate on samples of the training maps)")
    ap.add_argument("--exclude", default="", metavar="MAP,MAP",
                    help="training maps to leave out as well (cross-validation folds: tools/itm_blend_cv.py)")
    ap.add_argument("--out", type=Path, default=MODEL_PATH)
    ap.add_argument("--card", type=Path, default=CARD_PATH)
    ap.add_argument("--update-card", type=Path, default=None, metavar="BENCH_JSON",
                    help="only rewrite the model card from itm.json + bench/results/lighting.json")
    args = ap.parse_args(argv)
    if args.update_card:
        meta = json.loads(args.out.with_suffix(".json").read_text())
        summ = json.loads(args.update_card.read_text())["summary"]
        bench = {}
        for m, s in summ.items():
            h = s["heldout_real"]
            t = s.get("seconds_per_1024x512")
            bench[m] = (f"diffuse si-RMSE {h['diffuse_si_rmse']:.3f}, glossy {h['glossy_si_rmse']:.3f}, "
                        f"shadow-share error {h['shadow_share_error']:.3f}, "
                        f"{'n/a' if t is None else f'{t:.3f}'} s per 1024×512 frame (n = {h['n']})")
        write_card(args.card, meta, bench)
        return 0

    import torch

    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    t_start = time.time()
    log_lines: list[str] = []

    def log(msg):
        line = f"[{time.time() - t_start:7.1f}s] {msg}"
        print(line, flush=True)
        log_lines.append(line)

    if not HDR_DIR.is_dir():
        print(f"no HDR maps at {HDR_DIR}", file=sys.stderr)
        return 2
    exclude = tuple(x for x in args.exclude.split(",") if x)
    maps = load_maps(not args.no_synth, log, exclude)
    if args.procedural:
        add_procedural(maps, args.procedural, args.seed, log)
    val_maps = []
    if args.val_maps:
        real = [i for i, (name, _) in enumerate(maps) if map_source(name) == "real"]
        pick = set(np.random.default_rng(args.seed + 13).choice(real, size=args.val_maps, replace=False).tolist())
        val_maps = [m for i, m in enumerate(maps) if i in pick]
        maps = [m for i, m in enumerate(maps) if i not in pick]
        log(f"validation maps (not trained on): {[n for n, _ in val_maps]}")
    names = np.array([n for n, _ in maps])
    if args.cache and args.cache.is_file():
        cached = np.load(args.cache, allow_pickle=False)
        if "maps" not in cached or not np.array_equal(cached["maps"], names):
            print(f"--cache {args.cache}: built from other maps than this run trains on (see --val-maps, "
                  "--procedural); give another cache file", file=sys.stderr)
            return 2
        data = cached["data"]
        log(f"dataset: {len(data)} samples from {args.cache}")
    else:
        data = build_dataset(maps, args.samples, args.seed, args.data_minutes * 60.0, log,
                             args.procedural_share, args.mix)
        if args.cache:
            np.savez(args.cache, data=data.astype(np.float32), maps=names)
    data_t = torch.tensor(data)
    if val_maps:
        val = torch.tensor(build_dataset(val_maps, max(96, len(data) // 12), args.seed + 29, 120.0, log))
        train = data_t
    else:
        n_val = min(max(len(data) // 20, 8), len(data) // 2)
        val, train = data_t[:n_val], data_t[n_val:]
    if len(train) == 0 or len(val) == 0:
        print(f"{len(data)} samples are too few to train and validate on; raise --samples", file=sys.stderr)
        return 2

    model = build_model(torch)
    n_params = sum(p.numel() for p in model.parameters())
    log(f"model: {n_params} parameters")
    init_steps = 0
    if args.init:
        import onnx
        from onnx import numpy_helper

        inits = {i.name: numpy_helper.to_array(i) for i in onnx.load(str(args.init)).graph.initializer}
        sd = model.state_dict()
        missing = [k for k in sd if k not in inits or tuple(inits[k].shape) != tuple(sd[k].shape)]
        if missing:
            print(f"--init {args.init}: weights do not match the model ({missing[:3]}...)", file=sys.stderr)
            return 2
        model.load_state_dict({k: torch.tensor(inits[k].copy()) for k in sd})
        try:
            init_steps = int(json.loads(args.init.with_suffix(".json").read_text()).get("total_steps",
                             json.loads(args.init.with_suffix(".json").read_text())["steps"]))
        except Exception:
            init_steps = 0
        log(f"warm start from {args.init} ({init_steps} earlier steps)")
    loss_fn = Loss(torch, args.share_weight)
    opt = torch.optim.Adam(model.parameters(), lr=args.lr)
    rng = np.random.default_rng(args.seed + 1)
    budget = args.minutes * 60.0
    t_train = time.time()
    step = 0
    history = []
    best = None                      # (step, validation-map loss, weights) with --val-maps
    while True:
        frac = step / args.steps if args.steps else (time.time() - t_train) / budget
        if frac >= 1.0:
            break
        for g in opt.param_groups:
            g["lr"] = args.lr * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(frac, 1.0))))
        idx = rng.integers(0, len(train), args.batch)
        b = train[idx]
        shift = int(rng.integers(0, F.MODEL_W))
        b = torch.roll(b, shift, dims=3)
        if rng.random() < 0.5:
            b = torch.flip(b, dims=(3,))
        pred = compose(torch, b, model(to_inputs(torch, b)))
        loss, parts = loss_fn(pred, b[:, 5:8])
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        if step % 100 == 0:
            with torch.no_grad():
                vp = compose(torch, val, model(to_inputs(torch, val)))
                vl, vparts = loss_fn(vp, val[:, 5:8])
            history.append({"step": step, "loss": loss.item(), "val": float(vl)})
            if val_maps and (best is None or float(vl) < best[1]):
                best = (step, float(vl), {k: v.detach().clone() for k, v in model.state_dict().items()})
            log(f"step {step} lr {opt.param_groups[0]['lr']:.2e} loss {loss.item():.4f} val {float(vl):.4f} "
                + " ".join(f"{k} {float(v):.3f}" for k, v in vparts.items()))
        step += 1
    log(f"trained {step} steps in {time.time() - t_train:.0f} s")
    if best is not None:
        model.load_state_dict(best[2])
        log(f"early stopping: step {best[0]} had the lowest validation-map loss ({best[1]:.4f})")

    model.eval()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".tmp.onnx")
    dummy = torch.zeros(1, F.N_IN, F.MODEL_H, F.MODEL_W)
    torch.onnx.export(model, dummy, str(tmp), input_names=["x"], output_names=["log_y"],
                      opset_version=17, dynamo=False)
    os.replace(tmp, args.out)
    size = args.out.stat().st_size
    log(f"exported {args.out} ({size / 1e6:.2f} MB)")

    with torch.no_grad():
        vp = compose(torch, val, model(to_inputs(torch, val)))
        vl, vparts = loss_fn(vp, val[:, 5:8])
    used = step if best is None else best[0]
    meta = {"schema_version": 1, "date": date.today().isoformat(),
            "command": " ".join(["python", "tools/train_itm.py"] + (argv if argv is not None else sys.argv[1:])),
            "seed": args.seed, "steps": used,
            "val_maps": [n for n, _ in val_maps], "batch": args.batch, "share_weight": args.share_weight,
            "init": str(args.init) if args.init else None, "total_steps": init_steps + used, "samples": int(len(data)), "parameters": int(n_params),
            "onnx_bytes": int(size), "holdout": HOLDOUT, "train_maps": [n for n, _ in maps],
            "shares": source_shares(args.procedural_share),
            "val_loss": float(vl), "val_parts": {k: float(v) for k, v in vparts.items()},
            "machine": {"cpu": _cpu(), "cores": os.cpu_count(), "python": platform.python_version(),
                        "torch": torch.__version__},
            "wall_seconds": round(time.time() - t_start, 1), "history": history}
    (args.out.with_suffix(".json")).write_text(json.dumps(meta, indent=2) + "\n")
    write_card(args.card, meta)
    log(f"wrote {args.card}")
    return 0


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def write_card(path: Path, meta: dict, bench: dict | None = None) -> None:
    real = [n for n in meta["train_maps"] if map_source(n) == "real"]
    synth = [n for n in meta["train_maps"] if map_source(n) == "synth"]
    proc = [n for n in meta["train_maps"] if map_source(n) == "procedural"]
    lines = [
        "# ITM model card: resources/models/itm.onnx",
        "",
        "Learned inverse tone mapping for 360° equirect LDR frames (`lighting.itm`, method `learned`).",
        "",
        "## What it does",
        "Input (1, 6, 64, 128): the frame's inverse-sRGB linear RGB (area-averaged to 128×64 with",
        "solid-angle weights, encoded x^(1/2.2)), the soft saturation mask, the all-channels-white mask,",
        "sin(latitude). Output (1, 3, 64, 128): log y ≥ 0, the radiance of each cell's saturated part",
        "in units of the clip level. HDR = inverse sRGB + each cell's extra energy m_low · (y − 1),",
        "spread smoothly over the cell's saturated pixels ∝ soft mask (`lighting/itm/features.py`);",
        "unsaturated pixels stay inverse sRGB.",
        f"U-Net (wrap-around columns, global-context branch), {meta['parameters']:,} parameters, "
        f"{meta['onnx_bytes'] / 1e6:.2f} MB ONNX (opset 17). Run with onnxruntime only.",
        "",
        "## Data",
        f"- Real maps (../shared/assets/hdr, {len(real)}): {', '.join(real)}",
        f"- Synthetic maps ({len(synth)}): `engine.synth.render_synthetic` env frames, "
        f"seeds/lights {SYNTH_SEEDS}",
        f"- Procedural maps ({len(proc)}: {sum('outdoor' in n for n in proc)} outdoor, "
        f"{sum('indoor' in n for n in proc)} indoor): tools/procedural_env.py",
        "- Sample shares: " + (", ".join(f"{k} {v:.0%}" for k, v in meta["shares"].items())
                               if proc else "every map equally often"),
        f"- **Held out, never read by the trainer**: {', '.join(meta['holdout'])}",
        f"- {meta['samples']} samples: random rotation (any yaw, pitch/roll σ 4.6°), mirror, 25 % 2× "
        "downscale, auto exposure (median luminance → key 0.08–0.45), camera curve (sRGB 40 %, "
        "gamma 1.8–2.4 30 %, extended-Reinhard shoulder white 2–24 + sRGB 30 %), clip, 8 bit; yaw "
        "rolls and mirrors again per batch.",
        "",
        "## Training",
        f"- Command: `{meta['command']}` (seed {meta['seed']}, {meta['steps']} Adam steps"
        + (f" after a warm start from {meta['init']} ({meta['total_steps']} steps in all)" if meta.get("init") else "")
        + f", batch {meta['batch']}, "
        f"cosine LR, 1 CPU thread, {meta['wall_seconds']:.0f} s wall, torch {meta['machine']['torch']})",
        f"- Machine: {meta['machine']['cpu']}, {meta['machine']['cores']} cores",
        "- Loss: multi-scale solid-angle log-L1 + si-RMSE of diffuse/glossy sphere renders + shadow-share "
        f"error × {meta.get('share_weight', 2.0):g} (definitions in lighting/hdr_metrics.py)",
        f"- Validation loss (5 % of samples, training maps): {meta['val_loss']:.4f} "
        + ", ".join(f"{k} {v:.3f}" for k, v in meta["val_parts"].items()),
        "",
        "## Metrics",
        "See bench/results/lighting.md (`python bench/lighting.py`): median diffuse/glossy si-RMSE,",
        "shadow-share error and time per 1024×512 frame on the held-out maps, per method.",
    ]
    if bench:
        lines += ["", "Medians on the held-out real maps (bench/results/lighting.md, 2-core machine):", ""]
        lines += [f"- {k}: {v}" for k, v in bench.items()]
    lines += ["", "## Limits",
              "- Issue targets on held-out maps (median diffuse si-RMSE ≤ 0.20, shadow-share error "
              "≤ 0.08) are not met by this model (see the medians above); it was trained for only "
              f"{meta.get('total_steps') or meta['steps']} steps on a shared 2-core machine.",
              "- Trained on 10 real maps + a few synthetic rooms: light sources unlike these (e.g. "
              "neon, fire, strong coloured lamps) get a generic expansion.",
              "- The camera curve is assumed sRGB at run time; other curves only within the "
              "augmentation range.", ""]
    path.write_text("\n".join(lines))


if __name__ == "__main__":
    raise SystemExit(main())
