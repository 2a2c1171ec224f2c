//! Hand regions: the rotated rectangle a palm detection gives, its enlargement into the
//! landmark model's crop, and the de-duplication of overlapping regions.
//!
//! Follows MediaPipe's `PalmDetectionDetectionToRoi` subgraph (in the `mediapipe==0.10.21`
//! wheel; source `mediapipe/modules/hand_landmark/palm_detection_detection_to_roi.pbtxt`):
//! `DetectionsToRectsCalculator` (`mediapipe/calculators/util/detections_to_rects_calculator.cc`)
//! turns a palm's box into a rectangle rotated so that the line from keypoint 0 (wrist) to
//! keypoint 2 (base of the middle finger) points up, and `RectTransformationCalculator`
//! (`mediapipe/calculators/util/rect_transformation_calculator.cc`) shifts it half its height
//! towards the fingers, makes it square on its long side and scales it by 2.6. The hand
//! tracking graph then drops regions overlapping a later one by IoU > 0.5
//! (`AssociationNormRectCalculator`, `mediapipe/calculators/util/association_calculator.h`).
//! [`pixel_roi`] and [`pad_roi`] are `GetRoi` and `PadRoi` of
//! `mediapipe/calculators/tensor/image_to_tensor_utils.cc`.
//!
//! ```
//! use detect::roi::{NormRect, RectTransform};
//! // An upright 100x100 px palm box in a 400x200 image: no rotation, moved up by half its
//! // height, then 2.6 times larger.
//! let r = NormRect { x_center: 0.5, y_center: 0.5, width: 0.25, height: 0.5, rotation: 0.0 };
//! let t = RectTransform::palm_to_hand().apply(&r, 400, 200);
//! assert_eq!((t.x_center, t.y_center), (0.5, 0.25));
//! assert_eq!((t.width, t.height), (0.25 * 2.6, 0.5 * 2.6));
//! ```
use crate::palm::Detection;

/// A rectangle relative to the image (`[0, 1]` over its width and height), rotated by
/// `rotation` radians about its centre (clockwise on screen, as y points down).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormRect {
    pub x_center: f32,
    pub y_center: f32,
    pub width: f32,
    pub height: f32,
    pub rotation: f32,
}

/// The same rectangle in pixels (`RotatedRect` of MediaPipe's image-to-tensor utilities).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RotatedRect {
    pub center_x: f32,
    pub center_y: f32,
    pub width: f32,
    pub height: f32,
    pub rotation: f32,
}

/// Wraps an angle into `[-pi, pi)`, as MediaPipe's `NormalizeRadians` (evaluated in f64).
pub fn normalize_radians(angle: f32) -> f32 {
    let a = angle as f64;
    let two_pi = 2.0 * std::f64::consts::PI;
    (a - two_pi * ((a + std::f64::consts::PI) / two_pi).floor()) as f32
}

/// Which palm keypoints set the hand's rotation, and the angle the line between them should
/// have: wrist (0) to middle-finger base (2) at 90 degrees, i.e. pointing up.
const ROTATION_START_KEYPOINT: usize = 0;
const ROTATION_END_KEYPOINT: usize = 2;
const ROTATION_TARGET_DEGREES: f32 = 90.0;

/// The palm's box as a [`NormRect`], rotated so that wrist-to-middle-finger points up
/// (`DetectionsToRectsCalculator` with the palm graph's options); `image_width` and
/// `image_height` in pixels make the angle right on non-square images.
pub fn palm_rect(det: &Detection, image_width: u32, image_height: u32) -> NormRect {
    let (w, h) = (image_width as f32, image_height as f32);
    let [x0, y0] = det.keypoints[ROTATION_START_KEYPOINT];
    let [x1, y1] = det.keypoints[ROTATION_END_KEYPOINT];
    let (x0, y0, x1, y1) = (x0 * w, y0 * h, x1 * w, y1 * h);
    // MediaPipe stores the target angle as a float computed from M_PI in double.
    let target = (std::f64::consts::PI * ROTATION_TARGET_DEGREES as f64 / 180.0) as f32;
    let rotation = normalize_radians(target - (-(y1 - y0)).atan2(x1 - x0));
    NormRect {
        x_center: det.xmin + det.width / 2.0,
        y_center: det.ymin + det.height / 2.0,
        width: det.width,
        height: det.height,
        rotation,
    }
}

/// `RectTransformationCalculator`'s options (no extra rotation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RectTransform {
    pub scale_x: f32,
    pub scale_y: f32,
    /// Shifts along the rectangle's own axes, in units of its width and height.
    pub shift_x: f32,
    pub shift_y: f32,
    /// Make the rectangle square on its longer side (in pixels) before scaling.
    pub square_long: bool,
}

impl RectTransform {
    /// Palm box → landmark crop: scale 2.6, shift -0.5 (towards the fingers), square on the
    /// long side (`palm_detection_detection_to_roi.pbtxt`).
    pub const fn palm_to_hand() -> Self {
        RectTransform { scale_x: 2.6, scale_y: 2.6, shift_x: 0.0, shift_y: -0.5, square_long: true }
    }

    /// The transformed rectangle, for an image of `image_width` x `image_height` pixels.
    pub fn apply(&self, rect: &NormRect, image_width: u32, image_height: u32) -> NormRect {
        let (iw, ih) = (image_width as f32, image_height as f32);
        let (mut width, mut height) = (rect.width, rect.height);
        let rotation = rect.rotation;
        let mut out = *rect;
        if rotation == 0.0 {
            out.x_center += width * self.shift_x;
            out.y_center += height * self.shift_y;
        } else {
            let (s, c) = rotation.sin_cos();
            let x_shift = (iw * width * self.shift_x * c - ih * height * self.shift_y * s) / iw;
            let y_shift = (iw * width * self.shift_x * s + ih * height * self.shift_y * c) / ih;
            out.x_center += x_shift;
            out.y_center += y_shift;
        }
        if self.square_long {
            let long_side = (width * iw).max(height * ih);
            width = long_side / iw;
            height = long_side / ih;
        }
        out.width = width * self.scale_x;
        out.height = height * self.scale_y;
        out
    }
}

/// A relative rectangle in pixels (`GetRoi`).
pub fn pixel_roi(rect: &NormRect, image_width: u32, image_height: u32) -> RotatedRect {
    let (w, h) = (image_width as f32, image_height as f32);
    RotatedRect {
        center_x: rect.x_center * w,
        center_y: rect.y_center * h,
        width: rect.width * w,
        height: rect.height * h,
        rotation: rect.rotation,
    }
}

/// The whole image as a region (`GetRoi` without a rectangle).
pub fn whole_image(image_width: u32, image_height: u32) -> RotatedRect {
    let (w, h) = (image_width as f32, image_height as f32);
    RotatedRect { center_x: 0.5 * w, center_y: 0.5 * h, width: w, height: h, rotation: 0.0 }
}

/// Grows `roi` to the tensor's aspect ratio around its centre (letterboxing, `PadRoi` with
/// `keep_aspect_ratio`) and returns the padding `[left, top, right, bottom]` relative to the
/// tensor. `None` when the region has no area (MediaPipe fails on such a region).
pub fn pad_roi(roi: &mut RotatedRect, tensor_width: u32, tensor_height: u32) -> Option<[f32; 4]> {
    if !(roi.width > 0.0 && roi.height > 0.0) || tensor_width == 0 || tensor_height == 0 {
        return None;
    }
    let tensor_aspect = tensor_height as f32 / tensor_width as f32;
    let roi_aspect = roi.height / roi.width;
    let (mut vertical, mut horizontal) = (0.0, 0.0);
    if tensor_aspect > roi_aspect {
        roi.height = roi.width * tensor_aspect;
        vertical = (1.0 - roi_aspect / tensor_aspect) / 2.0;
    } else {
        roi.width = roi.height / tensor_aspect;
        horizontal = (1.0 - tensor_aspect / roi_aspect) / 2.0;
    }
    Some([horizontal, vertical, horizontal, vertical])
}

/// IoU of two relative rectangles, their rotation ignored (as MediaPipe's association does).
pub fn iou(a: &NormRect, b: &NormRect) -> f32 {
    let corner = |r: &NormRect| [r.x_center - r.width / 2.0, r.y_center - r.height / 2.0, r.width, r.height];
    crate::palm::iou_xywh(corner(a), corner(b))
}

/// Drops every region that a later one overlaps by IoU above `min_similarity` (0.5 in the hand
/// tracking graph); a survivor moves behind the regions it displaced. Each item carries data
/// along (the pipeline keeps the palm score with its region).
pub fn associate<T>(regions: Vec<(NormRect, T)>, min_similarity: f32) -> Vec<(NormRect, T)> {
    let mut kept: Vec<(NormRect, T)> = Vec::with_capacity(regions.len());
    for (rect, data) in regions {
        kept.retain(|(r, _)| iou(&rect, r) <= min_similarity);
        kept.push((rect, data));
    }
    kept
}

#[cfg(test)]
mod tests {
    use std::f32::consts::{FRAC_PI_2, PI};

    use super::*;
    use crate::palm::NUM_KEYPOINTS;

    fn palm(wrist: [f32; 2], middle: [f32; 2]) -> Detection {
        let mut keypoints = [[0.5; 2]; NUM_KEYPOINTS];
        keypoints[0] = wrist;
        keypoints[2] = middle;
        Detection { score: 0.9, xmin: 0.4, ymin: 0.3, width: 0.2, height: 0.1, keypoints }
    }

    fn close(a: f32, b: f32) -> bool {
        (a - b).abs() < 1e-6
    }

    /// Pixel sizes come from relative values times the image size: f32 rounding is 1e-5 px.
    fn close_px(a: f32, b: f32) -> bool {
        (a - b).abs() < 1e-4
    }

    #[test]
    fn rect_from_two_keypoints() {
        // Fingers straight up: no rotation.
        let r = palm_rect(&palm([0.5, 0.8], [0.5, 0.2]), 100, 100);
        assert!(close(r.rotation, 0.0), "{}", r.rotation);
        assert!(close(r.x_center, 0.5) && close(r.y_center, 0.35) && (r.width, r.height) == (0.2, 0.1), "{r:?}");
        // Fingers pointing right (+x): rotate by +90 degrees (clockwise on screen).
        let r = palm_rect(&palm([0.2, 0.5], [0.8, 0.5]), 100, 100);
        assert!(close(r.rotation, FRAC_PI_2), "{}", r.rotation);
        // Fingers pointing down: 180 degrees, wrapped to -pi.
        let r = palm_rect(&palm([0.5, 0.2], [0.5, 0.8]), 100, 100);
        assert!(close(r.rotation, -PI), "{}", r.rotation);
        // Pointing left: -90 degrees.
        let r = palm_rect(&palm([0.8, 0.5], [0.2, 0.5]), 100, 100);
        assert!(close(r.rotation, -FRAC_PI_2), "{}", r.rotation);
        // The angle is measured in pixels: (0.1, -0.1) relative on a 200x100 image is
        // (20, -10) px, atan2(10, 20) = 26.57 degrees above the x axis.
        let r = palm_rect(&palm([0.5, 0.5], [0.6, 0.4]), 200, 100);
        assert!(close(r.rotation, FRAC_PI_2 - 0.5f32.atan()), "{}", r.rotation);
    }

    #[test]
    fn rotated_rect_transformation_shifts_along_the_hand() {
        // A square 40x40 px box on a 200x100 image, fingers pointing right (rotation +90°):
        // the -0.5 shift moves it 20 px to the right, then it grows to 104 px.
        let r = NormRect { x_center: 0.5, y_center: 0.5, width: 0.2, height: 0.4, rotation: FRAC_PI_2 };
        let t = RectTransform::palm_to_hand().apply(&r, 200, 100);
        assert!(close(t.x_center, 0.6) && close(t.y_center, 0.5), "{t:?}");
        assert!(close_px(t.width * 200.0, 104.0) && close_px(t.height * 100.0, 104.0), "{t:?}");
        assert_eq!(t.rotation, FRAC_PI_2);
        // A non-square box becomes square on its long side in pixels.
        let r = NormRect { x_center: 0.5, y_center: 0.5, width: 0.1, height: 0.6, rotation: 0.0 };
        let t = RectTransform::palm_to_hand().apply(&r, 200, 100);
        assert!(close_px(t.width * 200.0, 60.0 * 2.6) && close_px(t.height * 100.0, 60.0 * 2.6), "{t:?}");
        assert!(close(t.y_center, 0.5 - 0.3), "{t:?}");
    }

    #[test]
    fn letterbox_padding_of_a_wide_and_a_tall_image() {
        let mut roi = whole_image(848, 565);
        let pad = pad_roi(&mut roi, 192, 192).unwrap();
        assert_eq!(pad, [0.0, (1.0 - 565.0 / 848.0) / 2.0, 0.0, (1.0 - 565.0 / 848.0) / 2.0]);
        assert_eq!((roi.width, roi.height, roi.center_x, roi.center_y), (848.0, 848.0, 424.0, 282.5));
        let mut roi = whole_image(300, 600);
        let pad = pad_roi(&mut roi, 192, 192).unwrap();
        assert_eq!(pad, [0.25, 0.0, 0.25, 0.0]);
        assert_eq!((roi.width, roi.height), (600.0, 600.0));
        let mut empty = whole_image(0, 10);
        assert_eq!(pad_roi(&mut empty, 192, 192), None);
    }

    #[test]
    fn association_keeps_the_later_of_overlapping_regions() {
        let r = |x: f32| NormRect { x_center: x, y_center: 0.5, width: 0.2, height: 0.2, rotation: 0.3 };
        // 0.5 and 0.52 overlap with IoU 0.18 / 0.22 = 0.82; 0.8 is apart.
        let out = associate(vec![(r(0.5), 'a'), (r(0.8), 'b'), (r(0.52), 'c')], 0.5);
        let tags: Vec<char> = out.iter().map(|(_, t)| *t).collect();
        assert_eq!(tags, ['b', 'c']);
        // IoU of disjoint regions is 0; of a region with itself, 1.
        assert_eq!(iou(&r(0.5), &r(0.75)), 0.0);
        assert!(close(iou(&r(0.5), &r(0.5)), 1.0));
    }

    #[test]
    fn radians_wrap_into_minus_pi_to_pi() {
        assert!(close(normalize_radians(3.0 * PI / 2.0), -FRAC_PI_2));
        assert!(close(normalize_radians(-3.0 * PI / 2.0), FRAC_PI_2));
        assert!(close(normalize_radians(0.25), 0.25));
    }
}
