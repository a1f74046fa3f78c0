//! Contact over time: one plan per sequence that keeps the two hands apart and
//! moves them smoothly through their contacts.
//!
//! A sequence is a video, so the push that stops the hands interpenetrating
//! cannot be decided frame by frame: doing so moved them by up to 12 cm, in a
//! direction and by a length chosen anew at each frame, and made vertices jump
//! by up to 133 mm between frames where the free motion moves them at most
//! 67 mm (issue 17). [`plan`] decides the push once for the whole sequence,
//! from what each frame of the free (unpushed) motion needs, measured along
//! each of the fixed directions [`PUSH_AXES`] by
//! [`super::collision::separations`]. The push moves each arm rigidly (see
//! [`crate::motion::SequencePlan::hands_at`]), so the measurements hold exactly
//! for the pushed hands.
//!
//! 1. **Which axis.** Each frame where the free hands touch is assigned one
//!    axis by dynamic programming over the sequence: the sum over those frames
//!    of the separation the assigned axis needs, plus [`SWITCH_COST`] times the
//!    distance between consecutive frames' axis vectors, is the smallest. So
//!    the axis changes while the hands touch only where that saves much. It
//!    never turns to the opposite axis (hands swapping sides) before the push
//!    along the old one has had the time to die down at [`PUSH_RATE`], not even
//!    through a frame or two on a third axis: the two would cancel, and no push
//!    along either would clear the frames between.
//! 2. **How far, over time.** The push is a sum of one separation per axis,
//!    each a function of time made smooth by [`smooth_separation`] from what
//!    the frames assigned to it need (0 elsewhere): the upper envelope of cones
//!    of slope [`PUSH_RATE`] (`max_j r_j − PUSH_RATE·|k − j|`), widened by a
//!    sliding maximum over [`SMOOTHING_FRAMES`] each side and averaged with a
//!    Hann window of the same radius. The average of a sliding maximum over
//!    the same radius is at least the value at the centre, so every frame gets
//!    at least what it needs along its axis; every step keeps the slope within
//!    [`PUSH_RATE`], and the average rounds the corners. The hands start
//!    yielding before they meet and part gently after; a change of axis is a
//!    cross-fade of two separations. Because the axes are fixed, the push
//!    changes between frames by at most [`PUSH_RATE`] per axis that is
//!    changing, usually one, two in a cross-fade.
//! 3. **Check.** Where separations along two axes overlap, or a larger
//!    separation than the smallest clear one touches again (shapes are not
//!    convex), a frame's hands may still touch: every pushed frame is checked
//!    with its whole push, one that touches needs the extra separation along
//!    its axis that clears it ([`super::collision::extra_separation`]), and
//!    step 2 is made again until every frame is clear.
//!
//! The plan depends on the sequence alone, so any frame can still be made alone
//! (at the cost of planning its sequence) and equals the same frame made within
//! its sequence.

use std::f64::consts::PI;

use nalgebra::Vector3;

use super::collision::{CollisionError, PUSH_AXES};

type V3 = Vector3<f64>;

/// The number of push axes.
const AXES: usize = PUSH_AXES.len();

/// Largest change (m) of a separation from one frame to the next: each hand
/// yields at most 3 mm per frame (9 cm/s at 30 frames per second) to a push.
pub const PUSH_RATE: f64 = 0.006;

/// Radius (frames) of the sliding maximum and of the Hann window that round
/// a separation's corners.
pub const SMOOTHING_FRAMES: usize = 4;

/// What changing the push axis between two touching frames costs when axes
/// are assigned, per unit of distance between the two axis vectors, in metres
/// of separation summed over frames: turning by 90° (a distance of √2) must
/// save about 30 cm of separation over the contact's frames, 1 cm a frame over
/// 30 frames, say.
pub const SWITCH_COST: f64 = 0.2;

/// Rounds of checking before giving up on a sequence whose frames keep
/// needing more separation.
const MAX_ROUNDS: usize = 8;

/// The push of every frame of a sequence of `frames` frames: the displacement
/// (m, world) of hand 0's arm; hand 1's moves by its negative.
///
/// `measure(k)` is [`super::collision::separations`] of frame `k`'s free
/// hands; `extra(k, shift, push_axis)` is
/// [`super::collision::extra_separation`] for them.
pub fn plan(
    frames: usize,
    measure: impl FnMut(usize) -> Option<[f64; AXES]>,
    mut extra: impl FnMut(usize, &V3, usize) -> Option<f64>,
) -> Result<Vec<V3>, CollisionError> {
    let needs: Vec<Option<[f64; AXES]>> = (0..frames).map(measure).collect();
    let assigned = assign_axes(&needs)?;
    // What each axis needs at each frame; 0 where it is not the frame's axis.
    let mut required = vec![vec![0.0; frames]; AXES];
    for (k, need) in needs.iter().enumerate() {
        if let (Some(need), Some(a)) = (need, assigned[k]) {
            required[a][k] = need[a];
        }
    }
    // The push and axis each frame was last found clear with: `extra` depends on nothing else,
    // so a frame whose push a round leaves unchanged is not checked again.
    let mut found_clear: Vec<Option<(V3, usize)>> = vec![None; frames];
    for _ in 0..MAX_ROUNDS {
        let separations: Vec<Vec<f64>> = required.iter().map(|r| smooth_separation(r)).collect();
        let pushes: Vec<V3> = (0..frames).map(|k| (0..AXES).map(|a| PUSH_AXES[a] * (0.5 * separations[a][k])).sum()).collect();
        let mut clear = true;
        for k in (0..frames).filter(|&k| pushes[k] != V3::zeros()) {
            // A frame that did not touch before the push is pushed further along its largest part.
            let a = assigned[k].unwrap_or_else(|| (0..AXES).max_by(|&x, &y| separations[x][k].total_cmp(&separations[y][k])).expect("axes"));
            if found_clear[k] == Some((pushes[k], a)) {
                continue;
            }
            let more = extra(k, &pushes[k], a).ok_or(CollisionError::Unresolvable)?;
            found_clear[k] = (more == 0.0).then_some((pushes[k], a));
            if more > 0.0 {
                required[a][k] = separations[a][k] + more;
                clear = false;
            }
        }
        if clear {
            return Ok(pushes);
        }
    }
    Err(CollisionError::Unsettled { rounds: MAX_ROUNDS })
}

/// Room (m) left between a push dying down along one axis and one rising along the opposite
/// axis, for the rounding of [`smooth_separation`] on both sides.
const OPPOSITE_MARGIN: f64 = 4.0 * SMOOTHING_FRAMES as f64 * PUSH_RATE;

/// The axis of each frame where the free hands touch (see the module documentation); `None`
/// for the frames where they do not.
///
/// [`best_axes`] keeps opposite axes apart only between consecutive touching frames, so a
/// path may still turn to the opposite axis too soon through a frame or two on a third one
/// (up, back, down: the pushes up and down then cancel, and no round of checks clears the
/// frames between). Each such frame's opposite axis is ruled out and the axes are assigned
/// again, until no push meets its opposite.
fn assign_axes(needs: &[Option<[f64; AXES]>]) -> Result<Vec<Option<usize>>, CollisionError> {
    let mut needs = needs.to_vec();
    loop {
        let assigned = best_axes(&needs)?;
        let Some((k, b)) = opposite_too_soon(&needs, &assigned) else { return Ok(assigned) };
        needs[k].as_mut().expect("an assigned frame touches")[b] = f64::INFINITY;
    }
}

/// The first touching frame, with its axis, whose push would meet the push of an earlier
/// frame along the opposite axis: where the earlier one has not died down at [`PUSH_RATE`]
/// before this one rises at it, with [`OPPOSITE_MARGIN`] to spare.
fn opposite_too_soon(needs: &[Option<[f64; AXES]>], assigned: &[Option<usize>]) -> Option<(usize, usize)> {
    // Per axis, the largest `need + PUSH_RATE · frame` of the frames assigned it so far: its
    // push reaches frame k with at least that less `PUSH_RATE · k`.
    let mut reach = [f64::NEG_INFINITY; AXES];
    for (k, (need, axis)) in needs.iter().zip(assigned).enumerate() {
        let (Some(need), Some(b)) = (need, *axis) else { continue };
        let opposite = (0..AXES).find(|&a| PUSH_AXES[a] == -PUSH_AXES[b]).expect("every push axis has its opposite");
        if reach[opposite] - PUSH_RATE * k as f64 + need[b] + OPPOSITE_MARGIN > 0.0 {
            return Some((k, b));
        }
        reach[b] = reach[b].max(need[b] + PUSH_RATE * k as f64);
    }
    None
}

/// The axis of each touching frame by dynamic programming: the smallest sum of needs and
/// switching costs, never turning from one touching frame to the next onto the opposite
/// axis before the old push can have died down.
fn best_axes(needs: &[Option<[f64; AXES]>]) -> Result<Vec<Option<usize>>, CollisionError> {
    // Changing to the opposite axis needs the push to die down in between: the separation
    // along the old axis falls to 0 and the one along the new axis rises from it, at
    // PUSH_RATE, with room for the rounding on both sides; closer than that they would cancel.
    let switch = |a: usize, b: usize, gap: usize, before: f64, now: f64| {
        let opposite = PUSH_AXES[a] == -PUSH_AXES[b];
        if opposite && (gap as f64) * PUSH_RATE < before + now + OPPOSITE_MARGIN {
            f64::INFINITY
        } else {
            SWITCH_COST * (PUSH_AXES[a] - PUSH_AXES[b]).norm()
        }
    };
    // Best total cost of the frames so far when the last touching one has each axis, and
    // for every touching frame which axis the one before it had on that best path.
    let mut total = [0.0; AXES];
    let mut came_from: Vec<(usize, [usize; AXES])> = Vec::new();
    let mut previous: Option<(usize, [f64; AXES])> = None;
    for (k, need) in needs.iter().enumerate() {
        let Some(need) = need else { continue };
        let mut next = [0.0; AXES];
        let mut from = [0; AXES];
        for b in 0..AXES {
            let cost = |a: usize| previous.map_or(0.0, |(j, before)| switch(a, b, k - j, before[a], need[b]));
            let (a, t) = (0..AXES).map(|a| (a, total[a] + cost(a))).min_by(|x, y| x.1.total_cmp(&y.1)).expect("axes");
            (next[b], from[b]) = (t + need[b], a);
        }
        total = next;
        came_from.push((k, from));
        previous = Some((k, *need));
    }
    let mut assigned = vec![None; needs.len()];
    let (mut a, best) = (0..AXES).map(|a| (a, total[a])).min_by(|x, y| x.1.total_cmp(&y.1)).expect("axes");
    if !best.is_finite() {
        return Err(CollisionError::Unresolvable);
    }
    for (k, from) in came_from.iter().rev() {
        assigned[*k] = Some(a);
        a = from[a];
    }
    Ok(assigned)
}

/// The Hann window of radius `r`: weights for offsets `−r..=r`, all positive.
fn hann(r: usize) -> impl Iterator<Item = (isize, f64)> {
    let r = r as isize;
    (-r..=r).map(move |d| (d, 0.5 * (1.0 + (PI * d as f64 / (r + 1) as f64).cos())))
}

/// A separation over the frames that is at least `required` at every frame,
/// changes by at most [`PUSH_RATE`] between frames, and has rounded corners
/// (see the module documentation for why each step keeps these).
pub fn smooth_separation(required: &[f64]) -> Vec<f64> {
    let n = required.len();
    let r = SMOOTHING_FRAMES;
    let mut cone = required.to_vec();
    for k in 1..n {
        cone[k] = cone[k].max(cone[k - 1] - PUSH_RATE);
    }
    for k in (1..n).rev() {
        cone[k - 1] = cone[k - 1].max(cone[k] - PUSH_RATE);
    }
    let widened: Vec<f64> = (0..n).map(|k| cone[k.saturating_sub(r)..(k + r + 1).min(n)].iter().copied().fold(0.0, f64::max)).collect();
    // Past the ends the widened separation is held constant, so the average keeps its slope
    // bound there too (each end value is the maximum over the frames next to it).
    let at = |k: usize, d: isize| widened[(k as isize + d).clamp(0, n as isize - 1) as usize];
    let total: f64 = hann(r).map(|(_, w)| w).sum();
    // The average is at least `required` but for rounding; the maximum makes that exact.
    (0..n).map(|k| (hann(r).map(|(d, w)| w * at(k, d)).sum::<f64>() / total).max(required[k])).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_separation_covers_the_requirement_and_changes_slowly() {
        // A sudden contact needing 10 cm, a short one of 1 mm, and one at the very end.
        let mut required = vec![0.0; 120];
        required[40] = 0.1;
        required[41] = 0.08;
        required[90] = 0.001;
        required[119] = 0.03;
        let s = smooth_separation(&required);
        for k in 0..s.len() {
            assert!(s[k] >= required[k], "frame {k}: {} below the required {}", s[k], required[k]);
            if k > 0 {
                assert!((s[k] - s[k - 1]).abs() <= PUSH_RATE + 1e-12, "frame {k}: changes by {}", s[k] - s[k - 1]);
            }
        }
        // It rises before the contact and is gone well after it.
        assert!(s[30] > 0.03 && s[0] == 0.0 && s[70] == 0.0, "{:?}", &s[..80]);
        // The corners are rounded: the change of the change stays well below the rate.
        let bend = (2..s.len()).map(|k| (s[k] - 2.0 * s[k - 1] + s[k - 2]).abs()).fold(0.0, f64::max);
        assert!(bend < 0.5 * PUSH_RATE, "{bend}");
    }

    #[test]
    fn the_axis_changes_only_where_that_saves_much_and_never_flips_in_a_hurry() {
        // Frames 20–29 are cheapest up (axis 3), frames 30–39 slightly cheaper sideways (axis 0):
        // one axis throughout. Frames 60–99 need 20 cm sideways but 2 cm forward: worth a change.
        let mut needs = vec![None; 140];
        needs[20..30].fill(Some([0.05, 0.5, 0.5, 0.03, 0.5, 0.5]));
        needs[30..40].fill(Some([0.03, 0.5, 0.5, 0.04, 0.5, 0.5]));
        needs[60..100].fill(Some([0.2, 0.5, 0.5, 0.5, 0.5, 0.02]));
        // Frames 110–114 are cheapest down, 118–122 up: too close to swap sides (the push of
        // 3 cm down cannot die down and rise 3 cm up in 4 frames), so they share an axis.
        needs[110..115].fill(Some([0.5, 0.5, 0.03, 0.5, 0.08, 0.5]));
        needs[118..123].fill(Some([0.5, 0.5, 0.5, 0.03, 0.08, 0.5]));
        let axes = assign_axes(&needs).unwrap();
        assert!(axes[20..40].iter().all(|&a| a == Some(3)), "{:?}", &axes[20..40]);
        assert!(axes[60..100].iter().all(|&a| a == Some(5)), "{:?}", &axes[60..100]);
        assert!(axes[..20].iter().chain(&axes[40..60]).all(Option::is_none));
        let swapping: Vec<_> = axes[110..123].iter().flatten().collect();
        assert!(swapping.windows(2).all(|w| PUSH_AXES[*w[0]] != -PUSH_AXES[*w[1]]), "{:?}", &axes[110..123]);
    }

    #[test]
    fn the_axis_never_turns_to_its_opposite_through_a_third_one() {
        // Seed 5's first sequence: up is cheapest, then for one frame back, then down. Up,
        // back, down keeps opposite axes apart between consecutive frames only; the pushes up
        // and down then cancelled and its frames never cleared.
        let mut needs = vec![None; 60];
        needs[10..23].fill(Some([0.5, 0.5, 0.5, 0.03, 0.5, 0.5]));
        needs[23] = Some([0.5, 0.5, 0.5, 0.2, 0.06, 0.5]);
        needs[24..41].fill(Some([0.5, 0.5, 0.03, 0.17, 0.15, 0.5]));
        let axes = assign_axes(&needs).unwrap();
        for (k, b) in axes.iter().enumerate().filter_map(|(k, b)| b.map(|b| (k, b))) {
            for (j, a) in axes[..k].iter().enumerate().filter_map(|(j, a)| a.map(|a| (j, a))) {
                if PUSH_AXES[a] == -PUSH_AXES[b] {
                    let room = (k - j) as f64 * PUSH_RATE - needs[j].unwrap()[a] - needs[k].unwrap()[b];
                    assert!(room >= OPPOSITE_MARGIN, "frames {j} and {k} pushed along opposite axes {a} and {b}: {:?}", &axes[10..41]);
                }
            }
        }
    }

    #[test]
    fn frames_still_touching_when_pushed_get_more_separation() {
        // Frame 10 was measured to need 2 cm sideways, but pushed its hands touch until 5 cm.
        let measure = |k: usize| (k == 10).then_some([0.02, 1.0, 1.0, 1.0, 1.0, 1.0]);
        let extra = |k: usize, shift: &V3, _: usize| Some(if k == 10 { (0.05 - 2.0 * shift.norm()).max(0.0) } else { 0.0 });
        let pushes = plan(30, measure, extra).unwrap();
        assert!((2.0 * pushes[10].norm() - 0.05).abs() < 1e-9, "{:?}", pushes[10]);
        assert!(pushes[10].normalize() == PUSH_AXES[0]);
        let unresolvable = plan(30, measure, |k, _: &V3, _: usize| (k != 10).then_some(0.0));
        assert!(matches!(unresolvable, Err(CollisionError::Unresolvable)));
    }
}
