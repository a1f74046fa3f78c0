//! Making the key pose set: named everyday and grasp poses, then samples
//! within the joint limits chosen by farthest-point sampling in joint-angle
//! space, every pose checked free of self-penetration on the posed mesh.

use dataset_spec::JointAngles;
use handmesh::inside::Solid;
use handmesh::penetration::self_penetrations;
use handmesh::TriMesh;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use thiserror::Error;

use super::{KeyPose, KeyPoseSet, JOINT_LIMITS};
use crate::assets::skinning::Shape;
use crate::assets::HandAsset;

/// Candidates drawn per requested sampled pose; farthest-point sampling picks among them.
const CANDIDATES_PER_POSE: usize = 20;

/// Why a key pose set cannot be made.
#[derive(Debug, Error)]
pub enum GenerateError {
    /// The named pose (the value) still penetrates itself with all its angles halved.
    #[error("named pose {0:?} penetrates itself on the default hand even at half its angles; its angles need adjusting")]
    NamedPosePenetrates(String),
    /// The random candidates ran out before enough of them were free of self-penetration.
    #[error("only {found} self-penetration-free poses among {tried} candidates; {wanted} were asked for")]
    TooFewCandidates {
        /// Sampled poses accepted.
        found: usize,
        /// Candidates drawn.
        tried: usize,
        /// Sampled poses needed (the count less the named poses).
        wanted: usize,
    },
    /// The posed mesh could not be made into a solid for the self-penetration test.
    #[error("checking self-penetration")]
    Collision(#[source] handmesh::inside::SolidError),
}

fn bone(finger: usize, segment: usize) -> usize {
    7 + (finger - 1) * 3 + (segment - 1)
}

/// Builder for named poses in a few anatomical numbers.
struct Named(KeyPose);

impl Named {
    fn new(name: &str) -> Self {
        Named(KeyPose::flat(name))
    }
    /// Finger 2..=5 (index..little): MCP, PIP, DIP flexion and MCP spread, degrees.
    fn finger(mut self, finger: usize, [mcp, pip, dip, spread]: [f64; 4]) -> Self {
        self.0.joints[bone(finger, 1)] = JointAngles { flexion: mcp, abduction: spread, twist: 0.0 };
        self.0.joints[bone(finger, 2)].flexion = pip;
        self.0.joints[bone(finger, 3)].flexion = dip;
        // Ring and little metacarpals arch the palm as the fingers close.
        if finger >= 4 {
            let arch = JOINT_LIMITS[3 + finger - 2].flexion.1 * (mcp.max(0.0) / 90.0);
            self.0.joints[3 + finger - 2].flexion = arch;
        }
        self
    }
    fn fingers(self, angles: [f64; 4]) -> Self {
        (2..=5).fold(self, |s, f| s.finger(f, angles))
    }
    /// Thumb: CMC flexion, abduction, twist; MCP and IP flexion, degrees.
    fn thumb(mut self, [cmc_flex, cmc_abd, cmc_twist, mcp, ip]: [f64; 5]) -> Self {
        self.0.joints[bone(1, 1)] = JointAngles { flexion: cmc_flex, abduction: cmc_abd, twist: cmc_twist };
        self.0.joints[bone(1, 2)].flexion = mcp;
        self.0.joints[bone(1, 3)].flexion = ip;
        self
    }
    fn wrist(mut self, flexion: f64, deviation: f64) -> Self {
        self.0.joints[2] = JointAngles { flexion, abduction: deviation, twist: 0.0 };
        self
    }
}

const FIST: [f64; 4] = [85.0, 100.0, 60.0, 0.0];
const STRAIGHT: [f64; 4] = [0.0, 0.0, 0.0, 0.0];
const THUMB_TUCKED: [f64; 5] = [40.0, 15.0, 25.0, 40.0, 30.0];

/// The named everyday and grasp poses.
pub fn named_poses() -> Vec<KeyPose> {
    let relaxed = |n: &str| {
        Named::new(n)
            .finger(2, [25.0, 35.0, 20.0, 5.0])
            .finger(3, [30.0, 40.0, 25.0, 0.0])
            .finger(4, [35.0, 45.0, 25.0, 5.0])
            .finger(5, [40.0, 50.0, 30.0, 10.0])
            .thumb([10.0, 25.0, 10.0, 15.0, 15.0])
    };
    let open = |n: &str| {
        Named::new(n)
            .finger(2, [0.0, 0.0, 0.0, 15.0])
            .finger(3, [0.0, 0.0, 0.0, 3.0])
            .finger(4, [0.0, 0.0, 0.0, 12.0])
            .finger(5, [0.0, 0.0, 0.0, 20.0])
            .thumb([-15.0, 40.0, 0.0, 0.0, 0.0])
    };
    vec![
        Named::new("flat").0,
        open("open").0,
        relaxed("relaxed").wrist(10.0, 0.0).0,
        Named::new("fist").fingers(FIST).thumb(THUMB_TUCKED).0,
        Named::new("point").fingers(FIST).finger(2, STRAIGHT).thumb(THUMB_TUCKED).0,
        Named::new("pinch")
            .finger(2, [40.0, 45.0, 25.0, 0.0])
            .finger(3, [30.0, 40.0, 20.0, 0.0])
            .finger(4, [35.0, 45.0, 25.0, 0.0])
            .finger(5, [40.0, 50.0, 30.0, 5.0])
            .thumb([30.0, 45.0, 25.0, 20.0, 25.0])
            .0,
        Named::new("ok")
            .finger(2, [45.0, 60.0, 40.0, 0.0])
            .finger(3, [10.0, 10.0, 5.0, 5.0])
            .finger(4, [10.0, 10.0, 5.0, 10.0])
            .finger(5, [10.0, 10.0, 5.0, 15.0])
            .thumb([30.0, 45.0, 25.0, 20.0, 30.0])
            .0,
        Named::new("thumbs_up").fingers(FIST).thumb([-15.0, 20.0, 0.0, 0.0, 0.0]).0,
        Named::new("peace").fingers(FIST).finger(2, [0.0, 0.0, 0.0, 12.0]).finger(3, [0.0, 0.0, 0.0, -8.0]).thumb(THUMB_TUCKED).0,
        Named::new("claw")
            .finger(2, [10.0, 80.0, 65.0, 10.0])
            .finger(3, [10.0, 80.0, 65.0, 0.0])
            .finger(4, [10.0, 80.0, 65.0, 10.0])
            .finger(5, [10.0, 80.0, 65.0, 15.0])
            .thumb([20.0, 30.0, 10.0, 30.0, 40.0])
            .0,
        Named::new("cylinder_grasp").fingers([50.0, 60.0, 40.0, 0.0]).thumb([20.0, 50.0, 30.0, 15.0, 15.0]).0,
        Named::new("sphere_grasp")
            .finger(2, [35.0, 45.0, 30.0, 12.0])
            .finger(3, [35.0, 45.0, 30.0, 3.0])
            .finger(4, [35.0, 45.0, 30.0, 10.0])
            .finger(5, [35.0, 45.0, 30.0, 18.0])
            .thumb([25.0, 45.0, 25.0, 15.0, 20.0])
            .0,
        Named::new("rock").fingers(FIST).finger(2, STRAIGHT).finger(5, [0.0, 0.0, 0.0, 10.0]).thumb(THUMB_TUCKED).0,
        Named::new("call_me").fingers(FIST).finger(5, [0.0, 0.0, 0.0, 20.0]).thumb([-15.0, 35.0, 0.0, 0.0, 0.0]).0,
        Named::new("three").fingers(FIST).finger(2, [0.0, 0.0, 0.0, 8.0]).finger(3, STRAIGHT).finger(4, [0.0, 0.0, 0.0, 8.0]).thumb(THUMB_TUCKED).0,
        Named::new("four")
            .finger(2, [0.0, 0.0, 0.0, 8.0])
            .finger(3, STRAIGHT)
            .finger(4, [0.0, 0.0, 0.0, 8.0])
            .finger(5, [0.0, 0.0, 0.0, 12.0])
            .thumb([35.0, 30.0, 25.0, 25.0, 25.0])
            .0,
        Named::new("tripod")
            .finger(2, [40.0, 40.0, 25.0, 0.0])
            .finger(3, [35.0, 45.0, 25.0, 0.0])
            .finger(4, [45.0, 55.0, 35.0, 0.0])
            .finger(5, [50.0, 60.0, 40.0, 5.0])
            .thumb([30.0, 45.0, 30.0, 20.0, 20.0])
            .0,
        Named::new("hook").fingers([0.0, 90.0, 70.0, 0.0]).thumb([0.0, 20.0, 0.0, 10.0, 10.0]).0,
        Named::new("key_grip").fingers([60.0, 70.0, 40.0, 0.0]).thumb([10.0, 5.0, 0.0, 10.0, 10.0]).0,
        open("wave").wrist(-20.0, 15.0).0,
        relaxed("wrist_flexed").wrist(60.0, 0.0).0,
        Named::new("wrist_extended").wrist(-55.0, 0.0).0,
    ]
}

fn uniform(rng: &mut ChaCha8Rng, (lo, hi): (f64, f64)) -> f64 {
    if hi > lo {
        rng.random_range(lo..=hi)
    } else {
        lo
    }
}

/// A random pose within the limits. The fingers fan out together (one
/// spread drawn for the hand, as fingers cannot cross), each DIP follows two
/// thirds of its PIP (the usual coupling, Lee & Kunii 1995) with some
/// freedom, and MCP hyperextension is drawn less often than flexion.
fn sample(rng: &mut ChaCha8Rng, name: String) -> KeyPose {
    let mut pose = KeyPose::flat(&name);
    for (b, limits) in JOINT_LIMITS.iter().enumerate() {
        pose.joints[b] =
            JointAngles { flexion: uniform(rng, limits.flexion), abduction: uniform(rng, limits.abduction), twist: uniform(rng, limits.twist) };
    }
    let spread = uniform(rng, (-0.2, 1.0));
    for finger in 2..=5 {
        let limits = JOINT_LIMITS[bone(finger, 1)];
        let (lo, hi) = limits.abduction;
        let mcp = &mut pose.joints[bone(finger, 1)];
        mcp.flexion = uniform(rng, (-10.0, limits.flexion.1));
        mcp.abduction = (spread * if spread >= 0.0 { hi } else { -lo } + uniform(rng, (-3.0, 3.0))).clamp(lo, hi);
        let pip = pose.joints[bone(finger, 2)].flexion;
        let (lo, hi) = JOINT_LIMITS[bone(finger, 3)].flexion;
        pose.joints[bone(finger, 3)].flexion = (pip * 2.0 / 3.0 + uniform(rng, (-10.0, 10.0))).clamp(lo, hi);
    }
    pose
}

fn distance(a: &KeyPose, b: &KeyPose) -> f64 {
    a.joints
        .iter()
        .zip(&b.joints)
        .map(|(x, y)| (x.flexion - y.flexion).powi(2) + (x.abduction - y.abduction).powi(2) + (x.twist - y.twist).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// Whether the right hand in `pose` is free of self-penetration.
pub fn penetration_free(hand: &HandAsset, pose: &KeyPose) -> Result<bool, GenerateError> {
    let posed = hand.pose(&pose.pose(hand), &Shape::default());
    let solid = Solid::new(&TriMesh::new(posed.vertices, hand.mesh.triangles.clone())).map_err(GenerateError::Collision)?;
    Ok(self_penetrations(&solid).is_empty())
}

/// `pose` with every angle scaled by `s` (toward the flat hand).
fn scaled(pose: &KeyPose, s: f64) -> KeyPose {
    KeyPose {
        name: pose.name.clone(),
        joints: pose.joints.iter().map(|a| JointAngles { flexion: a.flexion * s, abduction: a.abduction * s, twist: a.twist * s }).collect(),
    }
}

/// The tightest version of `pose` free of self-penetration on this mesh,
/// scaling all angles toward the flat hand in steps down to `min_scale`
/// (a fist closes as far as the skin allows, and no further).
fn relax_until_free(hand: &HandAsset, pose: &KeyPose, step: f64, min_scale: f64) -> Result<Option<KeyPose>, GenerateError> {
    let mut s = 1.0;
    while s >= min_scale - 1e-9 {
        let candidate = scaled(pose, s);
        if penetration_free(hand, &candidate)? {
            return Ok(Some(candidate));
        }
        s -= step;
    }
    Ok(None)
}

/// The key pose set: the named poses, then `count − named` samples picked by
/// farthest-point sampling, each free of self-penetration on `hand`.
pub fn generate(hand: &HandAsset, count: usize, seed: u64, mut progress: impl FnMut(usize, usize)) -> Result<KeyPoseSet, GenerateError> {
    let mut chosen: Vec<KeyPose> = Vec::with_capacity(count);
    for p in named_poses().into_iter().take(count) {
        let name = p.name.clone();
        chosen.push(relax_until_free(hand, &p, 0.05, 0.5)?.ok_or(GenerateError::NamedPosePenetrates(name))?);
        progress(chosen.len(), count);
    }
    let wanted = count - chosen.len();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut candidates: Vec<KeyPose> = (0..wanted * CANDIDATES_PER_POSE).map(|i| sample(&mut rng, format!("sample_{i:04}"))).collect();
    let tried = candidates.len();
    let mut nearest: Vec<f64> = candidates.iter().map(|c| chosen.iter().map(|p| distance(c, p)).fold(f64::INFINITY, f64::min)).collect();
    while chosen.len() < count {
        let Some((i, _)) = nearest.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1).then(b.0.cmp(&a.0))) else {
            return Err(GenerateError::TooFewCandidates { found: chosen.len() - (count - wanted), tried, wanted });
        };
        let candidate = candidates.swap_remove(i);
        nearest.swap_remove(i);
        let Some(mut picked) = relax_until_free(hand, &candidate, 0.1, 0.6)? else { continue };
        picked.name = format!("sample_{:02}", chosen.len());
        for (c, d) in candidates.iter().zip(nearest.iter_mut()) {
            *d = d.min(distance(c, &picked));
        }
        chosen.push(picked);
        progress(chosen.len(), count);
    }
    Ok(KeyPoseSet { seed, count, generator: format!("synthgen {} poses generate", env!("CARGO_PKG_VERSION")), poses: chosen })
}
