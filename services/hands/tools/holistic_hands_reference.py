#!/usr/bin/env python3
"""Hands from the pose, as MediaPipe 0.10.14's Holistic derives them, one JSON line per image.

Holistic (`mp.solutions.holistic`, graph `HolisticLandmarkCpu`) runs no palm detector: for each
side its `HandLandmarksLeftAndRightCpu` subgraph takes the pose's wrist, pinky and index landmarks
(15/17/19 left, 16/18/20 right), gates them on the wrist's visibility (> 0.1), derives a hand ROI
(`HandLandmarksFromPoseToRecropRoi`), refines it with `hand_recrop.tflite`
(`HandRecropByRoiCpu`) and runs the hand landmark model there (`HandLandmarkCpu`).

Holistic's own outputs carry image landmarks only. This runner builds a graph from the same
registered subgraphs (so the same calculators and constants run) and adds one `HandLandmarkCpu`
node on the re-crop ROI, which also yields the world landmarks and the handedness the
reconstruction needs. In static-image mode that ROI is what Holistic's `HandTracking` uses (it
only reuses a previous frame's ROI, which a fresh image has not). `--check-holistic` also runs
`mp.solutions.holistic.Holistic(static_image_mode=True, model_complexity=1)` and reports how far
its hand landmarks are from ours (they should coincide).

Output: the schema of tools/mediapipe_reference.py (pose with image and world landmarks, hands
with handedness, landmarks and world_landmarks), every hand with an extra
"side": "left"|"right" (the pose side it came from, subject's anatomical side) and
"debug": {roi_from_pose, roi_from_recrop} (NormalizedRect fields). Handedness is the model's
own classification (legacy mirrored-image label), as the palm path reports it.

`--golden FILE` also writes the compact goldens services/hands/tests/mediapipe_equivalence.rs
reads (one line per image: source, and per hand side, handedness, the two ROIs and the image
landmarks' x, y rounded to 1e-5).

Run (the committed goldens):
    cd services/hands && ../../.venv-reference/bin/python tools/holistic_hands_reference.py \
        --base ../../../shared/data/dev $(jq -r .image ../../../shared/data/dev/manifest.jsonl) \
        --out /tmp/holistic.jsonl --golden tests/data/holistic_dev_hands.jsonl
"""
import argparse
import json
import os
import sys

import cv2
import numpy as np
from google.protobuf import text_format
from mediapipe.framework import calculator_pb2
from mediapipe.python.solution_base import SolutionBase

SIDES = {'left': (15, 17, 19), 'right': (16, 18, 20)}


def graph_text():
    g = [
        'input_stream: "IMAGE:image"',
        'input_side_packet: "MODEL_COMPLEXITY:model_complexity"',
        'input_side_packet: "SMOOTH_LANDMARKS:smooth_landmarks"',
        'input_side_packet: "ENABLE_SEGMENTATION:enable_segmentation"',
        'input_side_packet: "SMOOTH_SEGMENTATION:smooth_segmentation"',
        'input_side_packet: "USE_PREV_LANDMARKS:use_prev_landmarks"',
        'output_stream: "POSE_LANDMARKS:pose_landmarks"',
        'output_stream: "WORLD_LANDMARKS:pose_world_landmarks"',
        '''node {
  calculator: "PoseLandmarkCpu"
  input_stream: "IMAGE:image"
  input_side_packet: "MODEL_COMPLEXITY:model_complexity"
  input_side_packet: "SMOOTH_LANDMARKS:smooth_landmarks"
  input_side_packet: "ENABLE_SEGMENTATION:enable_segmentation"
  input_side_packet: "SMOOTH_SEGMENTATION:smooth_segmentation"
  input_side_packet: "USE_PREV_LANDMARKS:use_prev_landmarks"
  output_stream: "LANDMARKS:pose_landmarks"
  output_stream: "WORLD_LANDMARKS:pose_world_landmarks"
}''']
    for side, (w, p, i) in SIDES.items():
        g.append(f'output_stream: "{side}_hand_landmarks"')
        g.append(f'output_stream: "{side}_hand_world_landmarks"')
        g.append(f'output_stream: "{side}_handedness"')
        g.append(f'output_stream: "{side}_roi_from_pose"')
        g.append(f'output_stream: "{side}_roi_from_recrop"')
        g.append(f'''node {{
  calculator: "SplitNormalizedLandmarkListCalculator"
  input_stream: "pose_landmarks"
  output_stream: "{side}_hand_from_pose"
  options {{ [mediapipe.SplitVectorCalculatorOptions.ext] {{
    ranges {{ begin: {w} end: {w + 1} }} ranges {{ begin: {p} end: {p + 1} }}
    ranges {{ begin: {i} end: {i + 1} }} combine_outputs: true }} }}
}}
node {{
  calculator: "HandLandmarksFromPoseCpu"
  input_stream: "IMAGE:image"
  input_stream: "HAND_LANDMARKS_FROM_POSE:{side}_hand_from_pose"
  output_stream: "HAND_LANDMARKS:{side}_holistic_hand_landmarks"
  output_stream: "HAND_ROI_FROM_POSE:{side}_roi_from_pose"
  output_stream: "HAND_ROI_FROM_RECROP:{side}_roi_from_recrop"
}}
node {{
  calculator: "HandLandmarkCpu"
  input_stream: "IMAGE:image"
  input_stream: "ROI:{side}_roi_from_recrop"
  input_side_packet: "MODEL_COMPLEXITY:model_complexity"
  output_stream: "LANDMARKS:{side}_hand_landmarks"
  output_stream: "WORLD_LANDMARKS:{side}_hand_world_landmarks"
  output_stream: "HANDEDNESS:{side}_handedness"
}}''')
    return '\n'.join(g)


def _r(v):
    return round(float(v), 7)


def lm_list(lst, fields):
    return None if lst is None else [[_r(getattr(l, f)) for f in fields] for l in lst.landmark]


def rect_json(r):
    if r is None:
        return None
    return {k: _r(getattr(r, k)) for k in ('x_center', 'y_center', 'width', 'height', 'rotation')}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('images', nargs='+', help='image paths (relative to --base), in order')
    ap.add_argument('--base', default='.', help='folder the image paths are relative to')
    ap.add_argument('--out', required=True)
    ap.add_argument('--golden', help='also write the compact goldens here')
    ap.add_argument('--check-holistic', action='store_true',
                    help='also run mp.solutions.holistic and report the hand landmark distance')
    args = ap.parse_args()

    cfg = calculator_pb2.CalculatorGraphConfig()
    text_format.Parse(graph_text(), cfg)
    outputs = ['pose_landmarks', 'pose_world_landmarks']
    for side in SIDES:
        outputs += [f'{side}_hand_landmarks', f'{side}_hand_world_landmarks', f'{side}_handedness',
                    f'{side}_roi_from_pose', f'{side}_roi_from_recrop']
    sol = SolutionBase(graph_config=cfg, outputs=outputs, side_inputs={
        'model_complexity': 1, 'smooth_landmarks': False, 'enable_segmentation': False,
        'smooth_segmentation': False, 'use_prev_landmarks': False})
    holistic = None
    if args.check_holistic:
        import mediapipe as mp
        holistic = mp.solutions.holistic.Holistic(static_image_mode=True, model_complexity=1)
    worst = 0.0
    golden = open(args.golden, 'w') if args.golden else None
    with open(args.out, 'w') as out:
        for idx, src in enumerate(args.images):
            bgr = cv2.imread(os.path.join(args.base, src), cv2.IMREAD_COLOR)
            if bgr is None:
                out.write(json.dumps({'frame': idx, 'source': src, 'error': 'cannot read'}) + '\n')
                continue
            rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            r = sol.process(rgb)
            rec = {'frame': idx, 'source': src, 'mode': 'static',
                   'image_size': [int(rgb.shape[1]), int(rgb.shape[0])], 'timestamp_us': 33333 * (idx + 1),
                   'pose': None, 'hands': []}
            f5 = ['x', 'y', 'z', 'visibility', 'presence']
            if r.pose_landmarks is not None:
                rec['pose'] = {'landmarks': lm_list(r.pose_landmarks, f5),
                               'world_landmarks': lm_list(r.pose_world_landmarks, f5)}
            for side in SIDES:
                lms = getattr(r, f'{side}_hand_landmarks')
                if lms is None:
                    continue
                c = getattr(r, f'{side}_handedness').classification[0]
                rec['hands'].append({
                    'handedness': {'label': c.label, 'score': _r(c.score), 'index': int(c.index)},
                    'landmarks': lm_list(lms, ['x', 'y', 'z']),
                    'world_landmarks': lm_list(getattr(r, f'{side}_hand_world_landmarks'), ['x', 'y', 'z']),
                    'side': side,
                    'debug': {'roi_from_pose': rect_json(getattr(r, f'{side}_roi_from_pose')),
                              'roi_from_recrop': rect_json(getattr(r, f'{side}_roi_from_recrop'))}})
            if holistic is not None:
                # A fresh graph per image: Holistic's HandTracking would otherwise reuse the
                # previous image's hand ROI where it overlaps.
                holistic.reset()
                h = holistic.process(rgb)
                for side in SIDES:
                    theirs = getattr(h, f'{side}_hand_landmarks')
                    ours = next((x for x in rec['hands'] if x['side'] == side), None)
                    if (theirs is None) != (ours is None):
                        print(f'{src} {side}: holistic {"has" if theirs else "has no"} hand, ours differs',
                              file=sys.stderr)
                        continue
                    if theirs is not None:
                        a = np.array(lm_list(theirs, ['x', 'y']))
                        b = np.array(ours['landmarks'])[:, :2]
                        d = float(np.abs((a - b) * rgb.shape[1::-1]).max())
                        worst = max(worst, d)
            out.write(json.dumps(rec) + '\n')
            out.flush()
            if golden is not None:
                golden.write(json.dumps({'source': src, 'hands': [
                    {'side': x['side'], 'label': x['handedness']['label'],
                     'score': round(x['handedness']['score'], 5), **x['debug'],
                     'xy': [[round(p[0], 5), round(p[1], 5)] for p in x['landmarks']]}
                    for x in rec['hands']]}) + '\n')
    if golden is not None:
        golden.close()
    if holistic is not None:
        print(f'worst hand landmark difference vs mp.solutions.holistic: {worst:.4f} px', file=sys.stderr)


if __name__ == '__main__':
    main()
