"""Card fields a trained checkpoint carries beyond what the export writes by itself: the
per-layer exchange report (how many channels L_gamma drove under the threshold), what the
training saw (poses and landmarks from the native tracker, self-supervised losses and
their weights, the recipe), the classical references on its validation frames, and notes.

    .venv/bin/python models/make_card_extra.py runs/lite_v2/best.pt OUT.json
    CARD_JSON=OUT.json models/build_shipped.sh runs/lite_v2/best.pt out/sim-calib out/sim-test-999
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from acdc_export.model import load_checkpoint


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    ckpt_path, out = Path(argv[0]), Path(argv[1])
    model, ckpt = load_checkpoint(ckpt_path)
    conf = ckpt.get("train_conf", {})
    loss = conf.get("loss", {})
    data = ckpt.get("data", {})
    ref_file = ckpt_path.parent / "reference.json"  # written by the training loop
    reference = json.loads(ref_file.read_text()) if ref_file.is_file() else None
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                                text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = None
    steps = (ckpt.get("epoch", -1) + 1) * (conf.get("train", {}).get("max_steps_per_epoch") or 0)
    extra = {
        "exchange_report": model.exchange_report(),
        "training_signal": {
            "self_supervised": float(loss.get("w_supervised", 0.0)) == 0.0,
            "poses": data.get("pose_source"), "landmarks": data.get("sparse_source"),
            "losses": {k: loss.get(k) for k in ("w_photo", "w_sd", "w_sparse", "w_smooth",
                                                "w_gamma", "w_holdout", "w_supervised")},
            "holdout": conf.get("data", {}).get("holdout"),
            "crop": conf.get("data", {}).get("crop"),
            "optimiser_steps": steps,
            "recipe": "export/configs/lite.json", "code_commit": commit,
        },
        "validation_references": reference,
        "notes": (
            "ACDC-Net lite (three branches, max exchange after each block's bn2) at half "
            "resolution (net_scale 0.5) on an in-graph push-pull prior at full resolution; "
            "the learned residual moves the prior only where the sensor has no depth "
            "(residual_gate 'holes'). Trained self-supervised on simulator frames: the "
            "paper's photometric, sensor-depth, landmark, smoothness and gamma losses plus "
            "our hold-out term (sensor depth hidden from the input, the sensor's own depth "
            "as the target); poses and landmarks from the native tracker, no ground truth "
            "in the loss. Early in training (see training.epoch and optimiser_steps): in "
            "the holes it is close to its prior; docs/TRAINING.md has the curves."),
    }
    out.write_text(json.dumps(extra, indent=1))
    print(f"wrote {out}: {extra['exchange_report']['exchanged']} of "
          f"{extra['exchange_report']['of']} channels exchanged, {steps} steps")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
