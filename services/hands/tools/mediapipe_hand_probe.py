#!/usr/bin/env python3
"""MediaPipe 0.10.14's own hand-landmark step on a given image + ROI, to trace video-mode
differences (not used by any test).

Runs the calculators and options of the wheel's `handlandmarkcpu` subgraph (ImageToTensor
224x224 [0,1] keep_aspect_ratio, border unset = replicate; InferenceCalculatorCpu with XNNPACK on
hand_landmark_full.tflite) on an image and a NormalizedRect, and reports the presence flag, the
raw handedness, the 63 raw landmark values and the crop tensor. With a `--video-mode --debug`
record of shared/tools/mediapipe_reference.py it:
  * checks our crop (examples/dump_crop) and our model (examples/run_landmark_model) against
    MediaPipe's on MediaPipe's own tracked ROIs (--compare), and
  * measures how far MediaPipe's own output moves when its ROI moves by a tiny amount
    (--sensitivity FRAME HAND).

Set-up: scripts/setup.sh --reference (creates .venv-reference with mediapipe==0.10.14)
    (or the wheel in models/wheels/)
    .venv-reference/bin/python shared/tools/mediapipe_reference.py --video-mode --no-pose --debug \
        /work/shared/data/dev-sequence/frame_0*.jpg --out /tmp/mp_debug.jsonl
    cargo build -p mimic-hands --examples
    .venv-reference/bin/python services/hands/tools/mediapipe_hand_probe.py /tmp/mp_debug.jsonl --compare
    .venv-reference/bin/python services/hands/tools/mediapipe_hand_probe.py /tmp/mp_debug.jsonl --sensitivity 3 1
"""
import argparse
import json
import os
import subprocess
import tempfile

import cv2
import mediapipe as mp
import numpy as np
from google.protobuf import text_format
from mediapipe.framework import calculator_pb2
from mediapipe.framework.formats import rect_pb2
from mediapipe.python._framework_bindings import resource_util

GRAPH = r'''
input_stream: "image"
input_stream: "rect"
output_stream: "flag"
output_stream: "handed"
output_stream: "lms"
output_stream: "crop"
node { calculator: "ImageToTensorCalculator" input_stream: "IMAGE:image" input_stream: "NORM_RECT:rect"
  output_stream: "TENSORS:input_tensor"
  options { [mediapipe.ImageToTensorCalculatorOptions.ext] { output_tensor_width: 224 output_tensor_height: 224
    keep_aspect_ratio: true output_tensor_float_range { min: 0 max: 1 } } } }
node { calculator: "ConstantSidePacketCalculator" output_side_packet: "PACKET:model_path"
  options { [mediapipe.ConstantSidePacketCalculatorOptions.ext] { packet {
    string_value: "mediapipe/modules/hand_landmark/hand_landmark_full.tflite" } } } }
node { calculator: "LocalFileContentsCalculator" input_side_packet: "FILE_PATH:model_path"
  output_side_packet: "CONTENTS:blob"
  options { [mediapipe.LocalFileContentsCalculatorOptions.ext] { text_mode: false } } }
node { calculator: "TfLiteModelCalculator" input_side_packet: "MODEL_BLOB:blob" output_side_packet: "MODEL:model" }
node { calculator: "InferenceCalculatorCpu" input_stream: "TENSORS:input_tensor" output_stream: "TENSORS:out"
  input_side_packet: "MODEL:model"
  options { [mediapipe.InferenceCalculatorOptions.ext] { delegate { xnnpack { } } } } }
node { calculator: "SplitTensorVectorCalculator" input_stream: "out"
  output_stream: "t_lms" output_stream: "t_flag" output_stream: "t_hand" output_stream: "t_world"
  options { [mediapipe.SplitVectorCalculatorOptions.ext] { ranges { begin: 0 end: 1 } ranges { begin: 1 end: 2 }
    ranges { begin: 2 end: 3 } ranges { begin: 3 end: 4 } } } }
node { calculator: "TensorsToFloatsCalculator" input_stream: "TENSORS:t_flag" output_stream: "FLOAT:flag" }
node { calculator: "TensorsToFloatsCalculator" input_stream: "TENSORS:t_hand" output_stream: "FLOAT:handed" }
node { calculator: "TensorsToFloatsCalculator" input_stream: "TENSORS:t_lms" output_stream: "FLOATS:lms" }
node { calculator: "TensorsToFloatsCalculator" input_stream: "TENSORS:input_tensor" output_stream: "FLOATS:crop" }
'''
KEYS = ['x_center', 'y_center', 'width', 'height', 'rotation']
REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))


class Probe:
    def __init__(self):
        resource_util.set_resource_dir(os.path.dirname(os.path.dirname(mp.__file__)))
        self.graph = mp.CalculatorGraph(graph_config=text_format.Parse(GRAPH, calculator_pb2.CalculatorGraphConfig()))
        self.out = {}
        for s in ['flag', 'handed', 'lms', 'crop']:
            self.graph.observe_output_stream(s, lambda name, p: self.out.__setitem__(name, p))
        self.graph.start_run()
        self.ts = 0

    def run(self, rgb, rect):
        """(flag, handedness, raw landmarks [63], crop [224*224*3]) of MediaPipe on this ROI."""
        self.ts += 1
        self.graph.add_packet_to_input_stream('image', mp.packet_creator.create_image_frame(
            image_format=mp.ImageFormat.SRGB, data=rgb).at(self.ts))
        self.graph.add_packet_to_input_stream(
            'rect', mp.packet_creator.create_proto(rect_pb2.NormalizedRect(**rect)).at(self.ts))
        self.graph.wait_until_idle()
        g = mp.packet_getter
        return (g.get_float(self.out['flag']), g.get_float(self.out['handed']),
                np.array(g.get_float_list(self.out['lms'])), np.array(g.get_float_list(self.out['crop']), np.float32))


def load(dbg, frames_dir, f):
    return cv2.cvtColor(cv2.imread(os.path.join(frames_dir, dbg[f]['source'])), cv2.COLOR_BGR2RGB)


def compare(probe, dbg, frames_dir, target):
    """Our crop and model vs MediaPipe's on MediaPipe's tracked ROIs of every frame."""
    ex = os.path.join(target, 'debug', 'examples')
    rows, files = [], []
    tmp = tempfile.mkdtemp()
    for f in range(1, len(dbg)):
        rgb = load(dbg, frames_dir, f)
        for i, r in enumerate(dbg[f - 1]['debug']['hand_rois_from_landmarks']):
            flag, _, lms, crop = probe.run(rgb, r)
            mp_crop, our_crop = f'{tmp}/mp_{f}_{i}.f32', f'{tmp}/our_{f}_{i}.f32'
            crop.astype('<f4').tofile(mp_crop)
            subprocess.run([f'{ex}/dump_crop', os.path.join(frames_dir, dbg[f]['source']),
                            *[repr(r[k]) for k in KEYS], our_crop], check=True)
            levels = np.abs(np.round(np.fromfile(our_crop, '<f4') * 255) - np.round(crop * 255))
            rows.append((f, i, flag, lms, r['width'] * rgb.shape[1] / 224, int((levels > 0).sum()), levels.max()))
            files += [mp_crop, our_crop]
    out = subprocess.run([f'{ex}/run_landmark_model', *files], capture_output=True, text=True,
                         check=True).stdout.split('\n')
    for k, (f, i, flag, lms, px_per_crop_px, n_diff, max_diff) in enumerate(rows):
        a = np.array(out[2 * k].split(), float)
        b = np.array(out[2 * k + 1].split(), float)
        model_px = np.abs(a[2:] - lms).reshape(21, 3)[:, :2].max() * px_per_crop_px
        both_px = np.abs(b[2:] - lms).reshape(21, 3)[:, :2].max() * px_per_crop_px
        print(f'frame {f} hand {i}: crop values differing {n_diff} (max {max_diff:.0f} level) | flag MediaPipe '
              f'{flag:.5f}, ours on its crop {a[0]:.5f}, ours on our crop {b[0]:.5f} | worst landmark (image px): '
              f'model only {model_px:.4f}, crop + model {both_px:.4f}')


def sensitivity(probe, dbg, frames_dir, f, i):
    """MediaPipe's own output when its tracked ROI of frame f, hand i moves by dy pixels."""
    rgb = load(dbg, frames_dir, f)
    r0 = dbg[f - 1]['debug']['hand_rois_from_landmarks'][i]
    flag0, _, lms0, crop0 = probe.run(rgb, r0)
    px_per_crop_px = r0['width'] * rgb.shape[1] / 224
    for dy in [1e-4, 3e-4, 1e-3, 1e-2, 0.05, 0.1, -0.05, -0.1]:
        r = dict(r0, y_center=r0['y_center'] + dy / rgb.shape[0])
        flag, _, lms, crop = probe.run(rgb, r)
        n = int((np.round(crop * 255) != np.round(crop0 * 255)).sum())
        moved = np.abs(lms - lms0).reshape(21, 3)[:, :2].max() * px_per_crop_px
        print(f'frame {f} hand {i}: ROI moved {dy:+g} px -> {n} crop values change, flag {flag0:.4f} -> '
              f'{flag:.4f}, landmarks move up to {moved:.4f} px')


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('debug_jsonl', help='mediapipe_reference.py --video-mode --debug output')
    ap.add_argument('--frames', default='/work/shared/data/dev-sequence')
    ap.add_argument('--target', default=os.environ.get('CARGO_TARGET_DIR', os.path.join(REPO, 'target')))
    ap.add_argument('--compare', action='store_true')
    ap.add_argument('--sensitivity', nargs=2, type=int, metavar=('FRAME', 'HAND'))
    args = ap.parse_args()
    dbg = [json.loads(line) for line in open(args.debug_jsonl)]
    probe = Probe()
    if args.compare:
        compare(probe, dbg, args.frames, args.target)
    if args.sensitivity:
        sensitivity(probe, dbg, args.frames, *args.sensitivity)


if __name__ == '__main__':
    main()
