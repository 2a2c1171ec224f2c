//! The palm detector's post-processing: SSD anchors, decoding of the raw tensors into
//! scored boxes with 7 keypoints, weighted non-maximum suppression, letterbox removal.
//!
//! Everything follows MediaPipe's `PalmDetectionCpu` graph as compiled into the
//! `mediapipe==0.10.21` wheel (`mediapipe/modules/palm_detection/palm_detection_cpu.pbtxt`)
//! and the calculators it names: `SsdAnchorsCalculator`
//! (`mediapipe/calculators/tflite/ssd_anchors_calculator.cc`), `TensorsToDetectionsCalculator`
//! (`mediapipe/calculators/tensor/tensors_to_detections_calculator.cc`),
//! `NonMaxSuppressionCalculator` with the `WEIGHTED` algorithm
//! (`mediapipe/calculators/util/non_max_suppression_calculator.cc`) and
//! `DetectionLetterboxRemovalCalculator`
//! (`mediapipe/calculators/util/detection_letterbox_removal_calculator.cc`).
//!
//! Coordinates are relative: `[0, 1]` over the 192x192 model input until
//! [`Detection::remove_letterbox`] maps them to `[0, 1]` over the original image.
//!
//! ```
//! use detect::palm::{anchors, AnchorOptions, NUM_ANCHORS};
//! let a = anchors(&AnchorOptions::palm_detection_full());
//! assert_eq!(a.len(), NUM_ANCHORS);
//! assert_eq!((a[0].x_center, a[0].y_center, a[0].w), (0.5 / 24.0, 0.5 / 24.0, 1.0));
//! ```

/// Side of the palm detector's square input, in pixels.
pub const INPUT_SIDE: usize = 192;
/// Number of SSD anchors, rows of the model's outputs.
pub const NUM_ANCHORS: usize = 2016;
/// Values per anchor in the box tensor: box (4) and 7 keypoints (x, y).
pub const NUM_COORDS: usize = 18;
/// Palm keypoints per detection (wrist centre, index/middle/ring/pinky bases, thumb points).
pub const NUM_KEYPOINTS: usize = 7;

/// The options of MediaPipe's `SsdAnchorsCalculator` that the palm graph sets (and the
/// defaults of `ssd_anchors_calculator.proto` for the others).
#[derive(Debug, Clone, PartialEq)]
pub struct AnchorOptions {
    pub input_size_width: u32,
    pub input_size_height: u32,
    pub min_scale: f32,
    pub max_scale: f32,
    /// Anchor centre within its feature-map cell, in cells.
    pub anchor_offset_x: f32,
    pub anchor_offset_y: f32,
    pub num_layers: usize,
    pub strides: &'static [u32],
    pub aspect_ratios: &'static [f32],
    /// One more anchor per cell with this aspect ratio (0: none).
    pub interpolated_scale_aspect_ratio: f32,
    pub reduce_boxes_in_lowest_layer: bool,
    /// Every anchor gets width = height = 1 (the model predicts sizes in input pixels).
    pub fixed_anchor_size: bool,
}

impl AnchorOptions {
    /// The palm graph's anchors: 4 layers with strides 8, 16, 16, 16 on a 192x192 input,
    /// scales 0.1484375..0.75, aspect ratio 1, fixed anchor size. Gives 24x24x2 + 12x12x6 =
    /// 2016 anchors.
    pub const fn palm_detection_full() -> Self {
        AnchorOptions {
            input_size_width: 192,
            input_size_height: 192,
            min_scale: 0.1484375,
            max_scale: 0.75,
            anchor_offset_x: 0.5,
            anchor_offset_y: 0.5,
            num_layers: 4,
            strides: &[8, 16, 16, 16],
            aspect_ratios: &[1.0],
            interpolated_scale_aspect_ratio: 1.0,
            reduce_boxes_in_lowest_layer: false,
            fixed_anchor_size: true,
        }
    }
}

/// An SSD anchor: centre and size, relative to the model input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Anchor {
    pub x_center: f32,
    pub y_center: f32,
    pub w: f32,
    pub h: f32,
}

/// `SsdAnchorsCalculator`'s scale for layer `index` of `count`.
fn layer_scale(min_scale: f32, max_scale: f32, index: usize, count: usize) -> f32 {
    if count == 1 {
        (min_scale + max_scale) * 0.5
    } else {
        // The calculator mixes in a double (`* 1.0`), so this is evaluated in f64.
        (min_scale as f64 + (max_scale - min_scale) as f64 * index as f64 / (count as f64 - 1.0)) as f32
    }
}

/// The anchors in the order of the model's output rows: layer by layer (layers with the
/// same stride merged), row-major over the feature map, all anchors of a cell together.
pub fn anchors(opts: &AnchorOptions) -> Vec<Anchor> {
    let mut out = Vec::new();
    let n_strides = opts.strides.len();
    let mut layer = 0;
    while layer < opts.num_layers {
        let mut heights = Vec::new();
        let mut widths = Vec::new();
        let mut aspect_ratios = Vec::new();
        let mut scales = Vec::new();
        // Layers sharing a stride put their anchors into one feature map.
        let mut last = layer;
        while last < n_strides && opts.strides[last] == opts.strides[layer] {
            let scale = layer_scale(opts.min_scale, opts.max_scale, last, n_strides);
            if last == 0 && opts.reduce_boxes_in_lowest_layer {
                aspect_ratios.extend([1.0, 2.0, 0.5]);
                scales.extend([0.1, scale, scale]);
            } else {
                for &ar in opts.aspect_ratios {
                    aspect_ratios.push(ar);
                    scales.push(scale);
                }
                if opts.interpolated_scale_aspect_ratio > 0.0 {
                    let next = if last == n_strides - 1 { 1.0 } else { layer_scale(opts.min_scale, opts.max_scale, last + 1, n_strides) };
                    scales.push((scale * next).sqrt());
                    aspect_ratios.push(opts.interpolated_scale_aspect_ratio);
                }
            }
            last += 1;
        }
        for (ar, scale) in aspect_ratios.iter().zip(&scales) {
            let r = ar.sqrt();
            heights.push(scale / r);
            widths.push(scale * r);
        }
        let stride = opts.strides[layer] as f32;
        let fm_h = (opts.input_size_height as f32 / stride).ceil() as usize;
        let fm_w = (opts.input_size_width as f32 / stride).ceil() as usize;
        for y in 0..fm_h {
            for x in 0..fm_w {
                for k in 0..heights.len() {
                    let (w, h) = if opts.fixed_anchor_size { (1.0, 1.0) } else { (widths[k], heights[k]) };
                    out.push(Anchor {
                        x_center: (x as f32 + opts.anchor_offset_x) / fm_w as f32,
                        y_center: (y as f32 + opts.anchor_offset_y) / fm_h as f32,
                        w,
                        h,
                    });
                }
            }
        }
        layer = last;
    }
    out
}

/// A palm: score, axis-aligned box and keypoints, all relative (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// Sigmoid of the model's logit.
    pub score: f32,
    pub xmin: f32,
    pub ymin: f32,
    pub width: f32,
    pub height: f32,
    /// (x, y) of the 7 palm keypoints; 0 is the wrist, 2 the base of the middle finger.
    pub keypoints: [[f32; 2]; NUM_KEYPOINTS],
}

impl Detection {
    /// Maps a detection on the letterboxed model input back to the unpadded image;
    /// `padding` is `[left, top, right, bottom]`, relative to the model input.
    pub fn remove_letterbox(&mut self, padding: [f32; 4]) {
        let [left, top, right, bottom] = padding;
        let sx = 1.0 - (left + right);
        let sy = 1.0 - (top + bottom);
        self.xmin = (self.xmin - left) / sx;
        self.ymin = (self.ymin - top) / sy;
        self.width /= sx;
        self.height /= sy;
        for kp in &mut self.keypoints {
            kp[0] = (kp[0] - left) / sx;
            kp[1] = (kp[1] - top) / sy;
        }
    }
}

/// The palm graph's `TensorsToDetectionsCalculator` options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecodeOptions {
    /// Divisors of the raw x, y, w, h (the model predicts input pixels).
    pub x_scale: f32,
    pub y_scale: f32,
    pub w_scale: f32,
    pub h_scale: f32,
    /// Raw logits are clipped to `[-t, t]` before the sigmoid.
    pub score_clipping_thresh: f32,
    /// Boxes whose score is below this are dropped (`min_detection_confidence` of
    /// MediaPipe Hands, 0.5 by default).
    pub min_score_thresh: f32,
}

impl DecodeOptions {
    /// The palm graph's values with the given minimum score.
    pub const fn palm_detection_full(min_score_thresh: f32) -> Self {
        DecodeOptions { x_scale: 192.0, y_scale: 192.0, w_scale: 192.0, h_scale: 192.0, score_clipping_thresh: 100.0, min_score_thresh }
    }
}

/// Decodes the palm detector's outputs: `raw_boxes` is `Identity` (`[NUM_ANCHORS x 18]`,
/// row-major: x, y, w, h of the box and x, y of each keypoint, relative to the anchor),
/// `raw_scores` is `Identity_1` (`[NUM_ANCHORS]` logits). Keeps the detections scoring at
/// least `min_score_thresh`, in anchor order, dropping boxes with a negative or NaN size.
///
/// # Panics
/// When the slices do not hold `anchors.len()` rows (the pipeline checks the model's output
/// shapes when it loads the model).
#[track_caller]
pub fn decode(raw_boxes: &[f32], raw_scores: &[f32], anchors: &[Anchor], opts: &DecodeOptions) -> Vec<Detection> {
    assert_eq!(raw_boxes.len(), anchors.len() * NUM_COORDS, "raw box tensor size");
    assert_eq!(raw_scores.len(), anchors.len(), "raw score tensor size");
    let mut out = Vec::new();
    for (i, a) in anchors.iter().enumerate() {
        let t = opts.score_clipping_thresh;
        let logit = raw_scores[i].clamp(-t, t);
        let score = 1.0 / (1.0 + (-logit).exp());
        // `score < min` drops, so a NaN score (from a NaN logit) is kept by MediaPipe too;
        // its box is then NaN as well and dropped below.
        if score < opts.min_score_thresh {
            continue;
        }
        let r = &raw_boxes[i * NUM_COORDS..(i + 1) * NUM_COORDS];
        // `reverse_output_order: true`: the model writes x before y and w before h.
        let x_center = r[0] / opts.x_scale * a.w + a.x_center;
        let y_center = r[1] / opts.y_scale * a.h + a.y_center;
        let w = r[2] / opts.w_scale * a.w;
        let h = r[3] / opts.h_scale * a.h;
        let (xmin, ymin) = (x_center - w / 2.0, y_center - h / 2.0);
        let (xmax, ymax) = (x_center + w / 2.0, y_center + h / 2.0);
        let (width, height) = (xmax - xmin, ymax - ymin);
        if width < 0.0 || height < 0.0 || width.is_nan() || height.is_nan() {
            continue;
        }
        let mut keypoints = [[0.0; 2]; NUM_KEYPOINTS];
        for (k, kp) in keypoints.iter_mut().enumerate() {
            let o = 4 + 2 * k;
            *kp = [r[o] / opts.x_scale * a.w + a.x_center, r[o + 1] / opts.y_scale * a.h + a.y_center];
        }
        out.push(Detection { score, xmin, ymin, width, height, keypoints });
    }
    out
}

/// Intersection over union of two detections' boxes (`INTERSECTION_OVER_UNION` of
/// `NonMaxSuppressionCalculator`); 0 when they do not overlap.
pub fn iou(a: &Detection, b: &Detection) -> f32 {
    iou_xywh([a.xmin, a.ymin, a.width, a.height], [b.xmin, b.ymin, b.width, b.height])
}

/// Intersection over union of two axis-aligned boxes given as `[x0, y0, width, height]`, in
/// MediaPipe's `OverlapSimilarity` arithmetic; 0 when they do not overlap.
pub(crate) fn iou_xywh(a: [f32; 4], b: [f32; 4]) -> f32 {
    let [ax, ay, aw, ah] = a;
    let [bx, by, bw, bh] = b;
    let ix = (ax + aw).min(bx + bw) - ax.max(bx);
    let iy = (ay + ah).min(by + bh) - ay.max(by);
    if ix < 0.0 || iy < 0.0 {
        return 0.0;
    }
    let inter = ix * iy;
    let union = aw * ah + bw * bh - inter;
    if union > 0.0 {
        inter / union
    } else {
        0.0
    }
}

/// The palm graph's non-maximum suppression (`WEIGHTED`, IoU above `min_suppression_threshold`,
/// 0.3 in the graph): take the best remaining detection, gather every remaining detection
/// overlapping it (itself included), and replace it by their score-weighted mean box and
/// keypoints, keeping the best score. Output is by decreasing score.
pub fn weighted_nms(detections: &[Detection], min_suppression_threshold: f32) -> Vec<Detection> {
    let mut remaining: Vec<usize> = (0..detections.len()).collect();
    // Stable, by decreasing score (MediaPipe sorts index/score pairs the same way).
    remaining.sort_by(|&i, &j| detections[j].score.total_cmp(&detections[i].score));
    let mut out = Vec::new();
    while let Some(&top) = remaining.first() {
        let best = detections[top];
        let (candidates, rest): (Vec<usize>, Vec<usize>) =
            remaining.iter().partition(|&&i| iou(&detections[i], &best) > min_suppression_threshold);
        let mut merged = best;
        if !candidates.is_empty() {
            let mut total = 0.0f32;
            let (mut x0, mut y0, mut x1, mut y1) = (0.0f32, 0.0f32, 0.0f32, 0.0f32);
            let mut kps = [[0.0f32; 2]; NUM_KEYPOINTS];
            for &i in &candidates {
                let d = &detections[i];
                total += d.score;
                x0 += d.xmin * d.score;
                y0 += d.ymin * d.score;
                x1 += (d.xmin + d.width) * d.score;
                y1 += (d.ymin + d.height) * d.score;
                for (acc, kp) in kps.iter_mut().zip(&d.keypoints) {
                    acc[0] += kp[0] * d.score;
                    acc[1] += kp[1] * d.score;
                }
            }
            merged.xmin = x0 / total;
            merged.ymin = y0 / total;
            merged.width = x1 / total - merged.xmin;
            merged.height = y1 / total - merged.ymin;
            for (m, acc) in merged.keypoints.iter_mut().zip(&kps) {
                *m = [acc[0] / total, acc[1] / total];
            }
        }
        out.push(merged);
        remaining = rest;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn det(score: f32, xmin: f32, ymin: f32, size: f32) -> Detection {
        let mut keypoints = [[0.0; 2]; NUM_KEYPOINTS];
        keypoints[0] = [xmin, ymin];
        keypoints[2] = [xmin + size, ymin + size];
        Detection { score, xmin, ymin, width: size, height: size, keypoints }
    }

    #[test]
    fn anchors_follow_the_palm_graph_options() {
        let a = anchors(&AnchorOptions::palm_detection_full());
        assert_eq!(a.len(), 2016);
        // Layer 1 (stride 8): a 24x24 map, aspect ratio 1 plus the interpolated one = 2 per cell.
        let first = Anchor { x_center: 0.5 / 24.0, y_center: 0.5 / 24.0, w: 1.0, h: 1.0 };
        assert_eq!(a[0], first);
        assert_eq!(a[1], first);
        assert_eq!(a[2], Anchor { x_center: 1.5 / 24.0, ..first });
        // Row 1 starts after 24 cells x 2 anchors.
        assert_eq!(a[48], Anchor { y_center: 1.5 / 24.0, ..first });
        assert_eq!(a[1151], Anchor { x_center: 23.5 / 24.0, y_center: 23.5 / 24.0, w: 1.0, h: 1.0 });
        // Layers 2-4 (stride 16) share a 12x12 map: 3 layers x 2 = 6 anchors per cell.
        let second = Anchor { x_center: 0.5 / 12.0, y_center: 0.5 / 12.0, w: 1.0, h: 1.0 };
        for k in 0..6 {
            assert_eq!(a[1152 + k], second);
        }
        assert_eq!(a[1158], Anchor { x_center: 1.5 / 12.0, ..second });
        assert_eq!(a[2015], Anchor { x_center: 11.5 / 12.0, y_center: 11.5 / 12.0, w: 1.0, h: 1.0 });
    }

    #[test]
    fn anchor_sizes_without_fixed_size_use_the_layer_scales() {
        let opts = AnchorOptions { fixed_anchor_size: false, ..AnchorOptions::palm_detection_full() };
        let a = anchors(&opts);
        // Layer 0: scale 0.1484375; its interpolated anchor: sqrt(0.1484375 * scale_1), with
        // scale_1 = 0.1484375 + (0.75 - 0.1484375) / 3 = 0.3489583.
        assert!((a[0].w - 0.1484375).abs() < 1e-7);
        assert!((a[1].w - (0.1484375f32 * 0.348_958_34).sqrt()).abs() < 1e-6);
        // The last layer's interpolated anchor pairs 0.75 with 1.0.
        assert!((a[1157].w - 0.75f32.sqrt()).abs() < 1e-6);
    }

    #[test]
    fn decode_applies_anchor_offsets_scales_and_the_score_threshold() {
        let anchors = [
            Anchor { x_center: 0.25, y_center: 0.5, w: 1.0, h: 1.0 },
            Anchor { x_center: 0.75, y_center: 0.5, w: 1.0, h: 1.0 },
        ];
        let mut boxes = vec![0.0f32; 2 * NUM_COORDS];
        // Anchor 0: centre shifted by (+19.2, -9.6) px = (+0.1, -0.05), size 38.4 x 19.2 px.
        boxes[..4].copy_from_slice(&[19.2, -9.6, 38.4, 19.2]);
        boxes[4..6].copy_from_slice(&[-19.2, 96.0]); // keypoint 0
        let scores = [0.0f32, -3.0]; // sigmoid: 0.5 and 0.047
        let dets = decode(&boxes, &scores, &anchors, &DecodeOptions::palm_detection_full(0.5));
        assert_eq!(dets.len(), 1);
        let d = &dets[0];
        assert_eq!(d.score, 0.5);
        assert!((d.xmin - (0.35 - 0.1)).abs() < 1e-6 && (d.ymin - (0.45 - 0.05)).abs() < 1e-6);
        assert!((d.width - 0.2).abs() < 1e-6 && (d.height - 0.1).abs() < 1e-6);
        assert!((d.keypoints[0][0] - 0.15).abs() < 1e-6 && (d.keypoints[0][1] - 1.0).abs() < 1e-6);
        assert_eq!(d.keypoints[1], [0.25, 0.5]);
        // Logits beyond the clipping threshold saturate instead of overflowing.
        let dets = decode(&boxes, &[1e30, 1e30], &anchors, &DecodeOptions::palm_detection_full(0.5));
        assert_eq!(dets.len(), 2);
        assert_eq!(dets[0].score, 1.0);
        // A negative size is dropped.
        boxes[2] = -1.0;
        assert_eq!(decode(&boxes, &[5.0, -9.0], &anchors, &DecodeOptions::palm_detection_full(0.5)).len(), 0);
    }

    #[test]
    fn weighted_nms_merges_overlapping_boxes_by_score() {
        let a = det(0.9, 0.0, 0.0, 1.0);
        let b = det(0.6, 0.1, 0.0, 1.0); // IoU with a: 0.9 / 1.1 = 0.818
        let c = det(0.8, 3.0, 3.0, 1.0); // far away
        let d = det(0.7, 0.7, 0.0, 1.0); // IoU with a: 0.3 / 1.7 = 0.176, kept apart
        let out = weighted_nms(&[b, c, a, d], 0.3);
        assert_eq!(out.len(), 3);
        // First: a merged with b; weights 0.9 and 0.6; score stays a's.
        assert_eq!(out[0].score, 0.9);
        let xmin = (0.9 * 0.0 + 0.6 * 0.1) / 1.5;
        let xmax = (0.9 * 1.0 + 0.6 * 1.1) / 1.5;
        assert!((out[0].xmin - xmin).abs() < 1e-6 && (out[0].width - (xmax - xmin)).abs() < 1e-6);
        assert!((out[0].keypoints[2][0] - xmax).abs() < 1e-6);
        assert_eq!(out[0].ymin, 0.0);
        // Then c alone, then d alone: a cluster of one is reweighted by its own score, which
        // returns its box up to f32 rounding.
        for (got, want) in [(out[1], c), (out[2], d)] {
            assert_eq!(got.score, want.score);
            assert!((got.xmin - want.xmin).abs() < 1e-6 && (got.width - want.width).abs() < 1e-6);
            assert!((got.keypoints[2][0] - want.keypoints[2][0]).abs() < 1e-6);
        }
    }

    #[test]
    fn iou_of_hand_made_boxes() {
        assert_eq!(iou(&det(1.0, 0.0, 0.0, 2.0), &det(1.0, 1.0, 1.0, 2.0)), 1.0 / 7.0);
        assert_eq!(iou(&det(1.0, 0.0, 0.0, 1.0), &det(1.0, 2.0, 0.0, 1.0)), 0.0);
        assert_eq!(iou(&det(1.0, 0.0, 0.0, 1.0), &det(1.0, 0.0, 0.0, 1.0)), 1.0);
    }

    #[test]
    fn letterbox_removal_undoes_the_padding() {
        // A 848x565 image letterboxed into a square: vertical padding (1 - 565/848) / 2 each side.
        let pad = (1.0 - 565.0 / 848.0) / 2.0;
        let mut d = det(1.0, 0.5, pad, 0.25);
        d.remove_letterbox([0.0, pad, 0.0, pad]);
        assert!((d.ymin - 0.0).abs() < 1e-6 && (d.xmin - 0.5).abs() < 1e-6);
        assert!((d.height - 0.25 * 848.0 / 565.0).abs() < 1e-5 && (d.width - 0.25).abs() < 1e-6);
        assert!((d.keypoints[2][1] - 0.25 * 848.0 / 565.0).abs() < 1e-5);
    }
}
