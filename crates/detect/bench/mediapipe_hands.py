"""Times the official MediaPipe Hands solution (PyPI mediapipe==0.10.21) on photos.

The reference run of `cargo xtask bench-detect`: the same images, the same protocol as
`hamer bench --mode detect` (one warm-up call per image, then RUNS timed calls; medians per
image; sums over images divided by the hands found), MediaPipe's defaults in static-image
mode (max_num_hands=2, model_complexity=1, i.e. the `_full` models, min_detection_confidence
0.5). Writes the numbers as JSON.

usage: python mediapipe_hands.py --images FILE... --runs N --json OUT
"""
import argparse
import json
import os
import statistics
import time

import cv2
import mediapipe as mp


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--images", nargs="+", required=True)
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--json", required=True)
    args = parser.parse_args()

    rows = []
    with mp.solutions.hands.Hands(
        static_image_mode=True,
        max_num_hands=2,
        model_complexity=1,
        min_detection_confidence=0.5,
    ) as hands:
        for path in args.images:
            bgr = cv2.imread(path)
            if bgr is None:
                raise SystemExit(f"cannot read {path}")
            rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            result = hands.process(rgb)  # warm-up
            found = len(result.multi_hand_landmarks or [])
            times = []
            for _ in range(args.runs):
                t = time.perf_counter()
                hands.process(rgb)
                times.append((time.perf_counter() - t) * 1e3)
            rows.append({
                "image": os.path.basename(path),
                "width": rgb.shape[1],
                "height": rgb.shape[0],
                "hands": found,
                "detect_ms": statistics.median(times),
            })
    total = sum(r["detect_ms"] for r in rows)
    n_hands = sum(r["hands"] for r in rows)
    doc = {
        "mediapipe": mp.__version__,
        "runs": args.runs,
        "images": rows,
        "hands": n_hands,
        "detect_ms_per_image": total / len(rows),
        "detect_ms_per_hand": total / n_hands if n_hands else float("nan"),
    }
    tmp = args.json + ".tmp"
    with open(tmp, "w") as f:
        json.dump(doc, f, indent=2)
        f.write("\n")
    os.replace(tmp, args.json)


if __name__ == "__main__":
    main()
