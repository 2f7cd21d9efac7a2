//! The project's own walking clip for its default humanoid (`models/amp_humanoid.xml`),
//! generated from published gait curves, so the server runs with nothing downloaded.
//!
//! # Sources (facts used)
//! - Sagittal hip, knee and ankle angles over the gait cycle of adults at natural cadence: the
//!   characteristic points of the normative curves in D. A. Winter, *The Biomechanics and Motor
//!   Control of Human Gait: Normal, Elderly and Pathological*, 2nd ed., Univ. of Waterloo Press,
//!   1991, and J. Perry & J. M. Burnfield, *Gait Analysis: Normal and Pathological Function*,
//!   2nd ed., SLACK, 2010 (hip 30° flexion at initial contact, about −10° extension at 50–55%,
//!   peak flexion at 85–90%; knee 5° at contact, a 15–20° loading-response wave at 12–15%, near
//!   5° at 40%, 35–40° at toe-off (62%), peak 60° at 70–73%; ankle 0° at contact, −5° plantar
//!   flexion at 6%, 10° dorsiflexion at 45–48%, −15° at toe-off, neutral in swing). The tables
//!   below hold those points read off the published curves, rounded to the degree; the curves
//!   are least-squares Fourier series (5 harmonics) through them.
//! - Pelvis (Perry & Burnfield): transverse rotation ±4° (the side of the leg that swings
//!   forward leads), obliquity ±4° (contralateral drop in loading response), tilt ±1.5° twice a
//!   cycle about a static anterior tilt of about 10° (the published hip angle is measured from the
//!   tilted pelvis, so thigh-from-vertical = hip angle − 10°).
//! - Arm swing (M. P. Murray, S. B. Sepic, E. J. Barnard, "Patterns of sagittal rotation of the
//!   upper limbs in walking", *Physical Therapy* 47, 1967): the shoulder swings opposite to the
//!   hip of the same side, about 24° peak to peak, the elbow flexes 20° ± 8°, most when the arm
//!   is forward.
//! - Cadence 114 steps/min (cycle T = 1.05 s) and stride 1.26 m: speed 1.2 m/s, in the range of
//!   adults walking at natural speed (Winter: 105–120 steps/min, 1.2–1.4 m/s).
//!
//! # Construction (feet on the ground by construction)
//! Every leg is placed by **inverse kinematics from a foot trajectory** (ankle position and foot
//! pitch in the heading frame), in three parts of its own cycle (phase 0 = its heel strike):
//! - **stance** (0 – 62%): the foot is locked to its footprint and rolls: about the heel while
//!   toes are up (loading response, to 8%), flat, then about the toe (heel off from 35% to
//!   toe-off); the contact edge never moves and never leaves z = 0;
//! - **mid swing** (72 – 90%): the foot goes where the published hip, knee and ankle angles put
//!   it, raised where its sole would pass closer than 2.5 cm to the ground (this model's ankle
//!   sits only 5 cm above its sole, lower than a human's), which flexes the knee up to about
//!   0.27 rad (15°) more than published;
//! - **early and late swing** (62 – 72%, 90 – 100%): cubic Hermite curves of the toe (early)
//!   or heel (late) position and of the foot pitch that match position and velocity at both
//!   ends, so the foot leaves the ground and lands with zero velocity; for the first and last
//!   4% of the cycle the toe only rises and the heel only descends (1.5 cm), so no sole point
//!   near the ground slides. (The price: the knee flexes abruptly when the toe is released,
//!   up to ~8 rad/s in one frame, and the pelvis has moved 5 cm meanwhile.)
//!
//! The footprint of each heel strike is where the published angles put the heel at contact, and
//! footprints follow each other by one step along x. The pelvis moves forward at constant speed;
//! its height is where the stance knee has its published flexion (the lower of the two legs'
//! heights in double support), smoothed to 3 harmonics of period ½ and lowered where a knee
//! holding a footprint would straighten beyond 5° (the published minimum).
//! The 2-link leg IK keeps the knee in the plane of hip, ankle and the lateral axis; the hip, knee
//! and ankle angles are then read from the segment rotations (hinge-triple angles, intrinsic XYZ).
//! The trunk counter-rotates against the pelvis, the head looks straight ahead, the arms swing.
//! The clip is sampled at 60 Hz over one cycle and loops (last frame = first frame advanced by
//! one stride).

use crate::clip::{Clip, MotionError};
use crate::library::MotionLibrary;
use crate::quat::{twist_angle, TripleAxes};
use glam::{DMat3, DQuat, DVec3};
use sim::data::quat_to_q;
use sim::model::{GeomKind, JointKind};
use sim::Model;
use std::f64::consts::{PI, TAU};
use std::sync::Arc;

const DEG: f64 = PI / 180.0;

/// Published key points (gait-cycle %, degrees): hip flexion (+) relative to the pelvis.
pub const HIP_FLEXION_DEG: [(f64, f64); 12] = [
    (0.0, 30.0),
    (10.0, 27.0),
    (20.0, 19.0),
    (30.0, 10.0),
    (40.0, 2.0),
    (50.0, -6.0),
    (55.0, -8.0),
    (60.0, -5.0),
    (70.0, 10.0),
    (80.0, 25.0),
    (87.0, 32.0),
    (95.0, 31.0),
];

/// Published key points (gait-cycle %, degrees): knee flexion (+).
pub const KNEE_FLEXION_DEG: [(f64, f64); 15] = [
    (0.0, 5.0),
    (5.0, 12.0),
    (12.0, 18.0),
    (20.0, 16.0),
    (30.0, 9.0),
    (40.0, 5.0),
    (50.0, 9.0),
    (55.0, 17.0),
    (62.0, 38.0),
    (68.0, 55.0),
    (73.0, 60.0),
    (80.0, 52.0),
    (88.0, 30.0),
    (95.0, 10.0),
    (98.0, 6.0),
];

/// Published key points (gait-cycle %, degrees): ankle dorsiflexion (+) / plantar flexion (−).
pub const ANKLE_DORSIFLEXION_DEG: [(f64, f64); 13] = [
    (0.0, 0.0),
    (6.0, -6.0),
    (12.0, -2.0),
    (20.0, 3.0),
    (30.0, 6.0),
    (40.0, 9.0),
    (47.0, 10.0),
    (55.0, 2.0),
    (62.0, -16.0),
    (67.0, -13.0),
    (75.0, -4.0),
    (85.0, 0.0),
    (92.0, 1.0),
];

/// Parameters of the generated walk (defaults: module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct GaitParams {
    /// Gait cycle (two steps), s.
    pub cycle_s: f64,
    /// Forward speed, m/s (stride = speed · cycle).
    pub speed: f64,
    /// Clip rate, Hz (rounded so that one cycle holds a whole number of frames).
    pub fps: f64,
    /// Static anterior pelvic tilt removed from the published hip angle, rad.
    pub pelvic_tilt_static: f64,
    /// Amplitude of the pelvis's transverse rotation (yaw), rad.
    pub pelvis_rotation: f64,
    /// Amplitude of the pelvic obliquity (roll; contralateral drop in loading response), rad.
    pub pelvis_obliquity: f64,
    /// Amplitude of the pelvic tilt (pitch, twice a cycle) about the static tilt, rad.
    pub pelvis_tilt: f64,
    /// Smallest stance knee flexion, rad (sets the pelvis height).
    pub min_stance_knee: f64,
    /// Shoulder swing amplitude (flexion, opposite to the hip of the same side), rad.
    pub shoulder_swing: f64,
    /// Mean shoulder flexion (negative: behind the trunk), rad.
    pub shoulder_mean: f64,
    /// Mean elbow flexion, rad.
    pub elbow_mean: f64,
    /// Elbow flexion amplitude (most flexed with the arm forward), rad.
    pub elbow_swing: f64,
    /// Arm abduction from the trunk, rad.
    pub arm_abduction: f64,
    /// Trunk forward lean, rad.
    pub trunk_lean: f64,
    /// End of the heel rocker (loading response), fraction of a leg's cycle from its heel strike.
    pub foot_flat: f64,
    /// Heel off (the foot starts to roll about the toe), fraction of a leg's cycle.
    pub heel_off: f64,
    /// Toe off (stance ends), fraction of a leg's cycle.
    pub toe_off: f64,
    /// Hermite blend window after toe-off (fraction of the cycle).
    pub early_swing: f64,
    /// Hermite blend window before heel strike (fraction of the cycle).
    pub late_swing: f64,
    /// Sole clearance enforced in mid swing (m): where the published angles would bring the
    /// foot lower (this model's ankle sits lower above its sole than a human's), the swing foot
    /// is raised and the knee and hip flex more.
    pub swing_clearance: f64,
    /// Time at the start and end of swing (fraction of the cycle) during which the toe only
    /// rises and the heel only descends, between the ground and `settle_height` (m).
    pub contact_settle: f64,
    /// Height the toe rises to and the heel descends from in the settle phases (m).
    pub settle_height: f64,
}

impl Default for GaitParams {
    fn default() -> Self {
        Self {
            cycle_s: 1.05,
            speed: 1.2,
            fps: 60.0,
            pelvic_tilt_static: 10.0 * DEG,
            pelvis_rotation: 4.0 * DEG,
            pelvis_obliquity: 4.0 * DEG,
            pelvis_tilt: 1.5 * DEG,
            min_stance_knee: 5.0 * DEG,
            shoulder_swing: 12.0 * DEG,
            shoulder_mean: -2.0 * DEG,
            elbow_mean: 20.0 * DEG,
            elbow_swing: 8.0 * DEG,
            arm_abduction: 6.0 * DEG,
            trunk_lean: 2.0 * DEG,
            foot_flat: 0.08,
            heel_off: 0.35,
            toe_off: 0.62,
            early_swing: 0.10,
            late_swing: 0.10,
            swing_clearance: 0.025,
            contact_settle: 0.04,
            settle_height: 0.015,
        }
    }
}

/// A periodic curve `a₀ + Σ_k a_k cos(2πkφ) + b_k sin(2πkφ)` over the phase φ ∈ [0, 1).
#[derive(Clone, Debug, PartialEq)]
pub struct Fourier {
    /// The mean `a₀`.
    pub a0: f64,
    /// Cosine coefficients `a_k`, k = 1, 2, ….
    pub a: Vec<f64>,
    /// Sine coefficients `b_k`, k = 1, 2, ….
    pub b: Vec<f64>,
    /// Frequency of the first harmonic in cycles per phase unit (1: period 1; 2: period ½).
    pub base: f64,
}

impl Fourier {
    /// Least-squares fit with `harmonics` harmonics to `(percent, degrees)` points (in radians).
    pub fn fit(points: &[(f64, f64)], harmonics: usize) -> Self {
        let pts: Vec<(f64, f64)> = points.iter().map(|&(p, d)| (p / 100.0, d * DEG)).collect();
        Self::fit_values(&pts, harmonics, 1.0)
    }

    /// Least-squares fit to `(phase, value)` points, harmonics of frequency `base`·k.
    pub fn fit_values(points: &[(f64, f64)], harmonics: usize, base: f64) -> Self {
        let n = 1 + 2 * harmonics;
        let basis = |phi: f64, out: &mut Vec<f64>| {
            out.clear();
            out.push(1.0);
            for k in 1..=harmonics {
                let w = TAU * base * k as f64 * phi;
                out.push(w.cos());
                out.push(w.sin());
            }
        };
        // Normal equations AᵀA x = Aᵀy.
        let mut ata = vec![0.0; n * n];
        let mut aty = vec![0.0; n];
        let mut row = Vec::with_capacity(n);
        for &(phi, value) in points {
            basis(phi, &mut row);
            for i in 0..n {
                aty[i] += row[i] * value;
                for j in 0..n {
                    ata[i * n + j] += row[i] * row[j];
                }
            }
        }
        let x = solve(&mut ata, &mut aty, n);
        Self {
            a0: x[0],
            a: (0..harmonics).map(|k| x[1 + 2 * k]).collect(),
            b: (0..harmonics).map(|k| x[2 + 2 * k]).collect(),
            base,
        }
    }

    /// Value at phase φ (rad).
    pub fn eval(&self, phi: f64) -> f64 {
        let mut v = self.a0;
        for k in 0..self.a.len() {
            let w = TAU * self.base * (k + 1) as f64 * phi;
            v += self.a[k] * w.cos() + self.b[k] * w.sin();
        }
        v
    }
}

/// Gaussian elimination with partial pivoting (small dense systems).
fn solve(a: &mut [f64], b: &mut [f64], n: usize) -> Vec<f64> {
    for c in 0..n {
        let p = (c..n)
            .max_by(|&i, &j| a[i * n + c].abs().total_cmp(&a[j * n + c].abs()))
            .unwrap_or(c);
        if p != c {
            for j in 0..n {
                a.swap(c * n + j, p * n + j);
            }
            b.swap(c, p);
        }
        let d = a[c * n + c];
        for i in c + 1..n {
            let f = a[i * n + c] / d;
            for j in c..n {
                a[i * n + j] -= f * a[c * n + j];
            }
            b[i] -= f * b[c];
        }
    }
    let mut x = vec![0.0; n];
    for i in (0..n).rev() {
        let s: f64 = (i + 1..n).map(|j| a[i * n + j] * x[j]).sum();
        x[i] = (b[i] - s) / a[i * n + i];
    }
    x
}

/// The published curves as Fourier series.
#[derive(Clone, Debug)]
pub struct GaitCurves {
    /// Hip flexion relative to the pelvis ([`HIP_FLEXION_DEG`]), rad over the leg's phase.
    pub hip: Fourier,
    /// Knee flexion ([`KNEE_FLEXION_DEG`]), rad over the leg's phase.
    pub knee: Fourier,
    /// Ankle dorsiflexion ([`ANKLE_DORSIFLEXION_DEG`]), rad over the leg's phase.
    pub ankle: Fourier,
}

impl GaitCurves {
    /// Least-squares fits with 5 harmonics through the published key points (module docs).
    pub fn published() -> Self {
        Self {
            hip: Fourier::fit(&HIP_FLEXION_DEG, 5),
            knee: Fourier::fit(&KNEE_FLEXION_DEG, 5),
            ankle: Fourier::fit(&ANKLE_DORSIFLEXION_DEG, 5),
        }
    }
}

#[derive(Clone, Copy, Debug)]
struct TripleRef {
    qadr: [usize; 3],
    q0: [f64; 3],
    axes: TripleAxes,
    range: [[f64; 2]; 3],
}

#[derive(Clone, Copy, Debug)]
struct HingeRef {
    qadr: usize,
    q0: f64,
    axis: DVec3,
}

fn triple(model: &Model, prefix: &str) -> Result<TripleRef, MotionError> {
    let mut ids = [0usize; 3];
    for (k, s) in ["x", "y", "z"].iter().enumerate() {
        let name = format!("{prefix}_{s}");
        ids[k] = model
            .joint_id(&name)
            .filter(|&j| model.joints[j].kind == JointKind::Hinge)
            .ok_or_else(|| {
                MotionError::model(model, format!("has no hinge {name:?} (default walk)"))
            })?;
    }
    let j = ids.map(|i| &model.joints[i]);
    if j[1].body != j[0].body || j[2].body != j[0].body {
        return Err(MotionError::model(
            model,
            format!("hinges {prefix}_x/y/z are not in one body"),
        ));
    }
    let axes = TripleAxes::new(j[0].axis, j[1].axis, j[2].axis).ok_or_else(|| {
        MotionError::model(model, format!("hinges {prefix}_x/y/z are not orthonormal"))
    })?;
    let qadr = j.map(|j| j.qpos_adr);
    let q0 = qadr.map(|a| model.qpos0[a]);
    let range = [0, 1, 2].map(|k| {
        if j[k].limited {
            [j[k].range[0] - q0[k], j[k].range[1] - q0[k]]
        } else {
            [f64::NEG_INFINITY, f64::INFINITY]
        }
    });
    Ok(TripleRef {
        qadr,
        q0,
        axes,
        range,
    })
}

fn hinge(model: &Model, name: &str) -> Result<HingeRef, MotionError> {
    let j = model
        .joint_id(name)
        .filter(|&j| model.joints[j].kind == JointKind::Hinge)
        .ok_or_else(|| {
            MotionError::model(model, format!("has no hinge {name:?} (default walk)"))
        })?;
    let j = &model.joints[j];
    Ok(HingeRef {
        qadr: j.qpos_adr,
        q0: model.qpos0[j.qpos_adr],
        axis: j.axis,
    })
}

fn body(model: &Model, name: &str) -> Result<usize, MotionError> {
    model
        .body_id(name)
        .ok_or_else(|| MotionError::model(model, format!("has no body {name:?} (default walk)")))
}

/// What the generator needs of the model: joints by name and leg geometry (right side; the left
/// is its mirror image).
struct Skeleton {
    root_qadr: usize,
    abdomen: TripleRef,
    neck: TripleRef,
    shoulder: [TripleRef; 2],
    elbow: [HingeRef; 2],
    hip: [TripleRef; 2],
    knee: [HingeRef; 2],
    ankle: [TripleRef; 2],
    /// Hip joint centres in the pelvis frame (right, left), m.
    hip_offset: [DVec3; 2],
    /// Hip–knee and knee–ankle lengths, m.
    l1: f64,
    l2: f64,
    /// Sole of the foot box in the foot frame: heel x, toe x, sole z (m).
    heel_x: f64,
    toe_x: f64,
    sole_z: f64,
}

const SIDES: [&str; 2] = ["right", "left"];

impl Skeleton {
    fn new(model: &Model) -> Result<Self, MotionError> {
        let pelvis = body(model, "pelvis")?;
        let root = model
            .joints
            .iter()
            .find(|j| j.kind == JointKind::Free && j.body == pelvis)
            .ok_or_else(|| MotionError::model(model, "pelvis has no free joint (default walk)"))?;
        let mut hip_offset = [DVec3::ZERO; 2];
        let mut lens = [(0.0, 0.0); 2];
        let mut soles = [(0.0, 0.0, 0.0); 2];
        for (s, side) in SIDES.iter().enumerate() {
            let thigh = body(model, &format!("{side}_thigh"))?;
            let shin = body(model, &format!("{side}_shin"))?;
            let foot = body(model, &format!("{side}_foot"))?;
            if model.bodies[thigh].parent != pelvis
                || model.bodies[shin].parent != thigh
                || model.bodies[foot].parent != shin
            {
                return Err(MotionError::model(
                    model,
                    format!("{side} leg is not pelvis → thigh → shin → foot"),
                ));
            }
            let (ps, pf) = (model.bodies[shin].pos, model.bodies[foot].pos);
            if ps.truncate().length() > 1e-9 || pf.truncate().length() > 1e-9 {
                return Err(MotionError::model(
                    model,
                    format!("{side} shin/foot are not straight below their parents"),
                ));
            }
            hip_offset[s] = model.bodies[thigh].pos;
            lens[s] = (-ps.z, -pf.z);
            let g = model
                .geoms
                .iter()
                .find(|g| g.body == foot && g.kind == GeomKind::Box)
                .ok_or_else(|| MotionError::model(model, format!("{side}_foot has no box geom")))?;
            soles[s] = (g.pos.x - g.size.x, g.pos.x + g.size.x, g.pos.z - g.size.z);
        }
        Ok(Self {
            root_qadr: root.qpos_adr,
            abdomen: triple(model, "abdomen")?,
            neck: triple(model, "neck")?,
            shoulder: [
                triple(model, "right_shoulder")?,
                triple(model, "left_shoulder")?,
            ],
            elbow: [hinge(model, "right_elbow")?, hinge(model, "left_elbow")?],
            hip: [triple(model, "right_hip")?, triple(model, "left_hip")?],
            knee: [hinge(model, "right_knee")?, hinge(model, "left_knee")?],
            ankle: [triple(model, "right_ankle")?, triple(model, "left_ankle")?],
            hip_offset,
            l1: lens[0].0,
            l2: lens[0].1,
            heel_x: soles[0].0,
            toe_x: soles[0].1,
            sole_z: soles[0].2,
        })
    }
}

/// Smoothstep 3x² − 2x³ on [0, 1].
fn smooth(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// A foot target: ankle position (m; x relative to the pelvis' forward position, y and z world)
/// and foot pitch (rad, toes up positive).
#[derive(Clone, Copy, Debug)]
struct FootTarget {
    ankle: DVec3,
    pitch: f64,
}

/// The generator: model skeleton, curves, parameters and the derived footprint geometry.
struct Gait<'a> {
    sk: Skeleton,
    curves: GaitCurves,
    p: &'a GaitParams,
    /// Pelvis height over the cycle (m), period ½ (both steps alike).
    z_curve: Fourier,
    /// Heel x relative to the pelvis at heel strike (m), and the foot's lateral position (m).
    d_ic: f64,
    foot_y: [f64; 2],
    /// Foot pitch at heel strike and at toe-off (rad).
    pitch_ic: f64,
    pitch_to: f64,
}

impl<'a> Gait<'a> {
    /// Pelvis world rotation at global phase φ: Rz(rotation)·Rx(obliquity)·Ry(tilt).
    fn pelvis_rot(&self, phi: f64) -> DQuat {
        let p = self.p;
        let yaw = p.pelvis_rotation * (TAU * phi).cos();
        let roll = -p.pelvis_obliquity * (TAU * (phi + 0.1)).sin();
        let tilt = p.pelvis_tilt * (2.0 * TAU * (phi - 0.45)).cos();
        DQuat::from_rotation_z(yaw) * DQuat::from_rotation_x(roll) * DQuat::from_rotation_y(tilt)
    }

    fn pelvis_yaw(&self, phi: f64) -> f64 {
        self.p.pelvis_rotation * (TAU * phi).cos()
    }

    /// Pelvis height at φ (m).
    fn pelvis_z(&self, phi: f64) -> f64 {
        self.z_curve.eval(phi)
    }

    /// Hip centre of leg `s` at φ (x relative to the pelvis) with the pelvis at height `z`.
    fn hip_centre_at(&self, s: usize, phi: f64, z: f64) -> DVec3 {
        DVec3::new(0.0, 0.0, z) + self.pelvis_rot(phi) * self.sk.hip_offset[s]
    }

    fn hip_centre(&self, s: usize, phi: f64) -> DVec3 {
        self.hip_centre_at(s, phi, self.pelvis_z(phi))
    }

    /// Leg phase of leg `s` at global phase φ (the left leg is half a cycle behind).
    fn leg_phase(s: usize, phi: f64) -> f64 {
        (phi - 0.5 * s as f64).rem_euclid(1.0)
    }

    /// The published leg pose at leg phase u: (thigh flexion from vertical, knee, ankle).
    fn published(&self, u: f64) -> (f64, f64, f64) {
        (
            self.curves.hip.eval(u) - self.p.pelvic_tilt_static,
            self.curves.knee.eval(u),
            self.curves.ankle.eval(u),
        )
    }

    /// Foot target where the published angles put the foot of leg `s` at global phase φ.
    fn published_foot(&self, s: usize, phi: f64) -> FootTarget {
        let u = Self::leg_phase(s, phi);
        let (th, k, a) = self.published(u);
        // Thigh Ry(−θ), shank Ry(−θ + k): segments point down (−z).
        let rt = DQuat::from_rotation_y(-th);
        let rs = DQuat::from_rotation_y(-th + k);
        let ankle = self.hip_centre(s, phi)
            + rt * DVec3::new(0.0, 0.0, -self.sk.l1)
            + rs * DVec3::new(0.0, 0.0, -self.sk.l2);
        FootTarget {
            ankle,
            pitch: th - k + a,
        }
    }

    /// Stance foot pitch at leg phase u ∈ [0, toe_off].
    fn stance_pitch(&self, u: f64) -> f64 {
        let p = self.p;
        if u < p.foot_flat {
            self.pitch_ic * (1.0 - smooth(u / p.foot_flat))
        } else if u < p.heel_off {
            0.0
        } else {
            let x = ((u - p.heel_off) / (p.toe_off - p.heel_off)).min(1.0);
            self.pitch_to * x * x
        }
    }

    /// Stance foot of leg `s`, `u` (leg phase) after the heel strike of its footprint (u may be
    /// slightly outside [0, toe_off] for derivatives): locked footprint, rolling about heel/toe.
    fn stance_foot(&self, s: usize, u: f64) -> FootTarget {
        let sk = &self.sk;
        let heel_x = self.d_ic - self.p.speed * u * self.p.cycle_s;
        let pitch = self.stance_pitch(u.clamp(0.0, self.p.toe_off));
        let r = DQuat::from_rotation_y(-pitch);
        let y = self.foot_y[s];
        let ankle = if pitch >= 0.0 {
            DVec3::new(heel_x, y, 0.0) - r * DVec3::new(sk.heel_x, 0.0, sk.sole_z)
        } else {
            let toe = DVec3::new(heel_x + sk.toe_x - sk.heel_x, y, 0.0);
            toe - r * DVec3::new(sk.toe_x, 0.0, sk.sole_z)
        };
        FootTarget { ankle, pitch }
    }

    /// The published foot of leg `s` at φ, raised where its sole would come closer to the
    /// ground than `swing_clearance` (the ankle is lifted by the smooth excess).
    fn swing_foot(&self, s: usize, phi: f64) -> FootTarget {
        let mut f = self.published_foot(s, phi);
        let x = self.p.swing_clearance - self.sole_low(f);
        let w = 0.01;
        let lift = if x <= 0.0 {
            0.0
        } else if x < w {
            x * x / (2.0 * w)
        } else {
            x - 0.5 * w
        };
        f.ankle.z += lift;
        f
    }

    /// Height of the lowest sole point of a foot target (m).
    fn sole_low(&self, f: FootTarget) -> f64 {
        let r = DQuat::from_rotation_y(-f.pitch);
        let h = (r * DVec3::new(self.sk.heel_x, 0.0, self.sk.sole_z)).z;
        let t = (r * DVec3::new(self.sk.toe_x, 0.0, self.sk.sole_z)).z;
        f.ankle.z + h.min(t)
    }

    /// A sole point (foot-frame offset `off`) of a foot target.
    fn point(f: FootTarget, off: DVec3) -> DVec3 {
        f.ankle + DQuat::from_rotation_y(-f.pitch) * off
    }

    /// The foot target of leg `s` at global phase φ (module docs).
    ///
    /// Early swing (toe-off + `early_swing`) follows the toe, late swing (the last
    /// `late_swing` before heel strike) the heel, in world coordinates: for the first
    /// `contact_settle` of early swing the toe only rises (to `settle_height`), and for the last
    /// `contact_settle` of late swing the heel only descends, so a sole point near the ground
    /// never slides. Positions, heights and pitch are cubic Hermite curves matching position and
    /// velocity at every joint.
    fn foot(&self, s: usize, phi: f64) -> FootTarget {
        let p = self.p;
        let u = Self::leg_phase(s, phi);
        let tc = p.cycle_s;
        let sp = p.speed * tc; // pelvis travel per unit of phase (m)
        let to = p.toe_off;
        let e_end = to + p.early_swing;
        let l_start = 1.0 - p.late_swing;
        let g = |v: f64| phi + (v - u); // global phase of leg phase v in this leg cycle
        let toe_off_pt = DVec3::new(self.sk.toe_x, 0.0, self.sk.sole_z);
        let heel_pt = DVec3::new(self.sk.heel_x, 0.0, self.sk.sole_z);
        let h = p.settle_height;
        if u < to {
            return self.stance_foot(s, u);
        }
        if u >= e_end && u < l_start {
            return self.swing_foot(s, phi);
        }
        let early = u < e_end;
        let (win, off, u_ref) = if early {
            (p.early_swing, toe_off_pt, to)
        } else {
            (p.late_swing, heel_pt, 1.0)
        };
        // World coordinates: relative + pelvis travel since u_ref.
        let world = |f: FootTarget, v: f64| Self::point(f, off) + DVec3::X * (sp * (v - u_ref));
        let world_rate = |f: &dyn Fn(f64) -> FootTarget, v: f64, back: bool| {
            let e = 1e-6;
            let (a, b) = if back { (-e, 0.0) } else { (0.0, e) };
            (world(f(b), v + b) - world(f(a), v + a)) / (e * tc)
        };
        let (f0, f1): (FootTarget, FootTarget);
        let (w0, w1, dw0, dw1, dp0, dp1);
        if early {
            let st = |x: f64| self.stance_foot(s, to + x);
            let sw = |x: f64| self.swing_foot(s, g(e_end) + x);
            f0 = st(0.0);
            f1 = sw(0.0);
            w0 = world(f0, to);
            w1 = world(f1, e_end);
            dw0 = world_rate(&st, to, true);
            dw1 = world_rate(&sw, e_end, false);
            dp0 = self.rate_back(st).pitch;
            dp1 = self.rate(sw).pitch;
        } else {
            let sw = |x: f64| self.swing_foot(s, g(l_start) + x);
            let st = |x: f64| self.stance_foot(s, x.max(0.0));
            f0 = sw(0.0);
            f1 = st(0.0);
            w0 = world(f0, l_start);
            w1 = world(f1, 1.0);
            dw0 = world_rate(&sw, l_start, false);
            dw1 = DVec3::ZERO;
            dp0 = self.rate(sw).pitch;
            dp1 = self.rate(st).pitch;
        }
        let span = win * tc;
        let x = (u - if early { to } else { l_start }) / win;
        let sigma = if early {
            p.contact_settle / win
        } else {
            1.0 - p.contact_settle / win
        };
        // Settling speed: a Hermite from rest to h with this end speed is monotone.
        let v_settle = 1.5 * h / (p.contact_settle * tc);
        let (xy, z) = if early {
            if x < sigma {
                let z = hermite1(w0.z, 0.0, h, v_settle, x / sigma, sigma * span);
                (w0.truncate(), z)
            } else {
                let y = (x - sigma) / (1.0 - sigma);
                let sp2 = (1.0 - sigma) * span;
                let xy = DVec3::new(
                    hermite1(w0.x, 0.0, w1.x, dw1.x, y, sp2),
                    hermite1(w0.y, 0.0, w1.y, dw1.y, y, sp2),
                    0.0,
                );
                (xy.truncate(), hermite1(h, v_settle, w1.z, dw1.z, y, sp2))
            }
        } else if x < sigma {
            let y = x / sigma;
            let sp2 = sigma * span;
            let xy = DVec3::new(
                hermite1(w0.x, dw0.x, w1.x, 0.0, y, sp2),
                hermite1(w0.y, dw0.y, w1.y, 0.0, y, sp2),
                0.0,
            );
            (xy.truncate(), hermite1(w0.z, dw0.z, h, -v_settle, y, sp2))
        } else {
            let y = (x - sigma) / (1.0 - sigma);
            let z = hermite1(h, -v_settle, w1.z, 0.0, y, (1.0 - sigma) * span);
            (w1.truncate(), z)
        };
        let pitch = hermite1(f0.pitch, dp0, f1.pitch, dp1, x, span);
        let pt_world = DVec3::new(xy.x, xy.y, z);
        let pt_rel = pt_world - DVec3::X * (sp * (u - u_ref));
        FootTarget {
            ankle: pt_rel - DQuat::from_rotation_y(-pitch) * off,
            pitch,
        }
    }

    /// Time derivative (per second) of a foot target as a function of the phase offset, by a
    /// one-sided difference forward of the offset 0 (targets are smooth inside each part).
    fn rate(&self, f: impl Fn(f64) -> FootTarget) -> FootTarget {
        let e = 1e-6;
        let (a, b) = (f(0.0), f(e));
        let dt = e * self.p.cycle_s;
        FootTarget {
            ankle: (b.ankle - a.ankle) / dt,
            pitch: (b.pitch - a.pitch) / dt,
        }
    }

    /// Like [`Self::rate`], by a difference backward of the offset 0.
    fn rate_back(&self, f: impl Fn(f64) -> FootTarget) -> FootTarget {
        let e = 1e-6;
        let (a, b) = (f(-e), f(0.0));
        let dt = e * self.p.cycle_s;
        FootTarget {
            ankle: (b.ankle - a.ankle) / dt,
            pitch: (b.pitch - a.pitch) / dt,
        }
    }

    /// Leg IK for leg `s` at φ: thigh, shank and foot world rotations, and whether the foot
    /// was within reach.
    fn leg(&self, s: usize, phi: f64) -> (DQuat, DQuat, DQuat, bool) {
        self.leg_ik(self.foot(s, phi), self.hip_centre(s, phi))
    }

    /// Knee flexion of leg `s` reaching `target` at φ with the pelvis at height `z` (−1 if out
    /// of reach).
    fn knee_at(&self, s: usize, phi: f64, z: f64, target: FootTarget) -> f64 {
        let (rt, rs, _, ok) = self.leg_ik(target, self.hip_centre_at(s, phi, z));
        if ok {
            twist_angle(rt.conjugate() * rs, DVec3::Y)
        } else {
            -1.0
        }
    }

    /// Pelvis height at which leg `s` reaches `target` at φ with knee flexion `knee` (bisection;
    /// the knee straightens as the pelvis rises).
    fn height_for_knee(&self, s: usize, phi: f64, knee: f64, target: FootTarget) -> f64 {
        let (mut lo, mut hi) = (0.3, 1.2);
        for _ in 0..60 {
            let z = 0.5 * (lo + hi);
            if self.knee_at(s, phi, z, target) > knee {
                lo = z;
            } else {
                hi = z;
            }
        }
        lo
    }

    /// 2-link leg IK: rotations of thigh, shank, foot for a foot target and a hip centre.
    fn leg_ik(&self, target: FootTarget, hc: DVec3) -> (DQuat, DQuat, DQuat, bool) {
        let sk = &self.sk;
        let d = target.ankle - hc;
        let reach = sk.l1 + sk.l2;
        let mut dist = d.length();
        let ok = dist <= reach - 1e-9;
        dist = dist.min(reach - 1e-9);
        let dh = d.normalize();
        // Knee axis: as lateral as possible, perpendicular to the hip–ankle line.
        let n = (DVec3::Y - dh * DVec3::Y.dot(dh)).normalize();
        let fwd = dh.cross(n);
        let (l1, l2) = (sk.l1, sk.l2);
        // Law of cosines: the thigh's angle from the hip–ankle line.
        let cos_a = ((l1 * l1 + dist * dist - l2 * l2) / (2.0 * l1 * dist)).clamp(-1.0, 1.0);
        let sin_a = (1.0 - cos_a * cos_a).sqrt();
        let u_thigh = dh * cos_a + fwd * sin_a;
        let knee = hc + u_thigh * l1;
        let ankle = hc + dh * dist;
        let u_shank = (ankle - knee).normalize();
        let frame = |down: DVec3| {
            let z = -down;
            DQuat::from_mat3(&DMat3::from_cols(n.cross(z), n, z))
        };
        let foot = DQuat::from_rotation_y(-target.pitch);
        (frame(u_thigh), frame(u_shank), foot, ok)
    }
}

/// Cubic Hermite from `a` (rate `da` per second) to `b` (rate `db`) at `s ∈ [0, 1]` over
/// `span` seconds.
fn hermite1(a: f64, da: f64, b: f64, db: f64, s: f64, span: f64) -> f64 {
    let (s2, s3) = (s * s, s * s * s);
    let h00 = 2.0 * s3 - 3.0 * s2 + 1.0;
    let h10 = s3 - 2.0 * s2 + s;
    let h01 = -2.0 * s3 + 3.0 * s2;
    let h11 = s3 - s2;
    a * h00 + da * (h10 * span) + b * h01 + db * (h11 * span)
}

/// Writes the angles of `local` into the triple (branch nearest to `near`, inside the range).
fn put_triple(t: &TripleRef, local: DQuat, q: &mut [f64], near: Option<&[f64]>) {
    let near = match near {
        Some(prev) => [0, 1, 2].map(|k| prev[t.qadr[k]] - t.q0[k]),
        None => [0.0; 3],
    };
    let th = t.axes.to_angles_ranged(local, near, t.range);
    for k in 0..3 {
        q[t.qadr[k]] = th[k] + t.q0[k];
    }
}

fn put_hinge(h: &HingeRef, local: DQuat, q: &mut [f64]) {
    q[h.qadr] = twist_angle(local, h.axis) + h.q0;
}

/// The default walking clip on `model` with the default [`GaitParams`].
pub fn generate(model: &Model) -> Result<Clip, MotionError> {
    generate_with(model, &GaitParams::default())
}

/// The default walking clip ([`generate`]) as a one-clip library on `model`, which must be the
/// default humanoid (same joint names and structure).
pub fn library(model: Arc<Model>) -> Result<MotionLibrary, MotionError> {
    let clip = generate(&model)?;
    MotionLibrary::new(model, vec![(clip, 1.0)])
}

/// The walking clip with parameters `p` (module docs). Errors if the model lacks the default
/// humanoid's bodies or joints, or the legs cannot reach the footprints.
pub fn generate_with(model: &Model, p: &GaitParams) -> Result<Clip, MotionError> {
    let sk = Skeleton::new(model)?;
    let curves = GaitCurves::published();
    let mut g = Gait {
        sk,
        curves,
        p,
        z_curve: Fourier {
            a0: 0.85,
            a: vec![],
            b: vec![],
            base: 2.0,
        },
        d_ic: 0.0,
        foot_y: [0.0; 2],
        pitch_ic: 0.0,
        pitch_to: 0.0,
    };
    // Footprint geometry from the published pose at heel strike (right leg, φ = 0) and toe-off.
    let set_geometry = |g: &mut Gait| {
        let ic = g.published_foot(0, 0.0);
        let r = DQuat::from_rotation_y(-ic.pitch);
        g.d_ic = (ic.ankle + r * DVec3::new(g.sk.heel_x, 0.0, g.sk.sole_z)).x;
        g.pitch_ic = ic.pitch.max(0.0);
        g.pitch_to = g.published_foot(0, p.toe_off).pitch.min(0.0);
        for s in 0..2 {
            g.foot_y[s] = g.hip_centre(s, 0.5 * s as f64).y;
        }
    };
    set_geometry(&mut g);
    // Pelvis height: where the stance knee has its published flexion (the lower of the two
    // heights in double support), as a smooth curve of period ½ (3 harmonics), lowered where it
    // would straighten a knee beyond `min_stance_knee` in stance or while a sole point is held
    // at its footprint (the settle phases at the ends of swing).
    let samples = 240;
    let mut raw = Vec::with_capacity(samples);
    let mut limit = Vec::with_capacity(samples);
    for i in 0..samples {
        let phi = 0.5 * i as f64 / samples as f64;
        let (mut z, mut zl) = (f64::INFINITY, f64::INFINITY);
        for s in 0..2 {
            let u = Gait::leg_phase(s, phi);
            // Stance, and the ends of swing where a sole point is held at its footprint: these
            // targets do not depend on the pelvis height.
            let settle = p.contact_settle;
            if u <= p.toe_off + settle || u >= 1.0 - settle {
                let target = g.foot(s, phi);
                zl = zl.min(g.height_for_knee(s, phi, p.min_stance_knee, target));
                if u <= p.toe_off {
                    let knee = g.curves.knee.eval(u);
                    z = z.min(g.height_for_knee(s, phi, knee, target));
                }
            }
        }
        if z.is_finite() {
            raw.push((phi, z));
        }
        limit.push((phi, zl));
    }
    let fit = Fourier::fit_values(&raw, 3, 2.0);
    let excess = limit
        .iter()
        .map(|&(phi, zl)| fit.eval(phi) - zl)
        .fold(0.0, f64::max);
    g.z_curve = Fourier {
        a0: fit.a0 - excess,
        ..fit
    };

    let n = ((p.cycle_s * p.fps).round() as usize).max(2);
    let fps = n as f64 / p.cycle_s;
    let fps = if (fps - p.fps).abs() < 1e-9 * p.fps {
        p.fps
    } else {
        fps
    };
    let nq = model.nq;
    let mut frames = vec![0.0; (n + 1) * nq];
    for f in 0..=n {
        let phi = f as f64 / n as f64;
        let t = phi * p.cycle_s;
        let (done, rest) = frames.split_at_mut(f * nq);
        let q = &mut rest[..nq];
        let prev = if f > 0 {
            Some(&done[(f - 1) * nq..])
        } else {
            None
        };
        q.copy_from_slice(&model.qpos0);
        let rp = g.pelvis_rot(phi);
        let ra = g.sk.root_qadr;
        q[ra] = p.speed * t;
        q[ra + 1] = 0.0;
        q[ra + 2] = g.pelvis_z(phi);
        quat_to_q(rp, q, ra + 3);
        // Trunk: counter-rotates against the pelvis, leans forward; head straight ahead.
        let torso =
            DQuat::from_rotation_z(-g.pelvis_yaw(phi)) * DQuat::from_rotation_y(p.trunk_lean);
        put_triple(&g.sk.abdomen, rp.conjugate() * torso, q, prev);
        put_triple(&g.sk.neck, torso.conjugate(), q, prev);
        for (s, side_name) in SIDES.iter().enumerate() {
            // Arms: the right arm swings forward with the left leg.
            let c = (TAU * (phi - 0.5 * s as f64)).cos();
            let flex = p.shoulder_mean - p.shoulder_swing * c;
            let elbow = p.elbow_mean - p.elbow_swing * c;
            let side = if s == 0 { -1.0 } else { 1.0 };
            let upper =
                DQuat::from_rotation_y(-flex) * DQuat::from_rotation_x(side * p.arm_abduction);
            put_triple(&g.sk.shoulder[s], torso.conjugate() * upper, q, prev);
            put_hinge(&g.sk.elbow[s], DQuat::from_rotation_y(-elbow), q);
            // Legs by IK.
            let (rt, rs, rf, ok) = g.leg(s, phi);
            // Out of reach in swing only straightens the leg a little short of its target; in
            // stance it would break the foot lock.
            if !ok && Gait::leg_phase(s, phi) <= p.toe_off {
                return Err(MotionError::model(
                    model,
                    format!(
                        "default walk: the {side_name} leg cannot reach its foot at phase {phi:.3}"
                    ),
                ));
            }
            put_triple(&g.sk.hip[s], rp.conjugate() * rt, q, prev);
            put_hinge(&g.sk.knee[s], rt.conjugate() * rs, q);
            put_triple(&g.sk.ankle[s], rs.conjugate() * rf, q, prev);
        }
    }
    Ok(Clip {
        name: "default_walk".into(),
        fps,
        nq,
        nv: model.nv,
        frames,
        looping: true,
    })
}
