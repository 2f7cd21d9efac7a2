//! Consistency of FK, velocities, Jacobians, RNEA, CRBA and ABA on random humanoid-like trees.
//!
//! Every test walks the same corpus: `N_TREES` MJCF models generated here from a seeded ChaCha
//! RNG (5–20 bodies branching like a humanoid, free root or fixed base, hinge triples, single
//! hinges, slides, ball joints alone in their body, joint offsets, every way of orienting a body,
//! every primitive geom with `size` or `fromto`, `<inertial>` with `diaginertia`/`fullinertia`,
//! default classes, armature, damping and stiffness), each at `N_STATES` random states (random
//! unit quaternions, hinge angles in [−π, π], q̇ ~ N(0, 1)).
//!
//! Checks (relative error = max|a − b| / max(1, max|b|)):
//! - (a) `M a + RNEA(q, q̇, 0) = RNEA(q, q̇, a) + armature·a` (RNEA excludes armature, CRBA
//!   includes it), and `compute_bias` = `RNEA(q, q̇, 0)`;
//! - (b) ABA inverts it: `M q̈_ABA + C = τ` (backward error), `q̈_ABA = q̈_CRBA`, and ABA driven
//!   by `τ = RNEA(q, q̇, a) + armature·a` returns `a`;
//! - (c) M is symmetric, has the sparsity of the dof tree, is positive definite (a dense
//!   Cholesky in this file succeeds), `factor_mass_matrix` succeeds and `Lᵀ D L` rebuilds M,
//!   `solve_mass_matrix(M x) = x`, and `M − diag(armature) = Σ_b m J_pᵀ J_p + J_rᵀ I J_r` with the
//!   point Jacobians at the COMs;
//! - (d) point Jacobians (`point_jacobian`) equal central differences of FK positions and
//!   orientations, one column per dof, with quaternion joints moved on SO(3) (free-joint ω in
//!   the body frame, ball ω in the child frame);
//! - (e) link velocities (`cvel`) equal differenced COM positions and orientations, and the
//!   kinetic energy `½ q̇ᵀ (M − diag(armature)) q̇` equals `Σ_b ½ (m |v_c|² + ωᵀ I ω)` computed
//!   from those differenced poses alone;
//! - (f) RNEA equals the Newton–Euler equations assembled body by body:
//!   `τ = Σ_b J_pᵀ m (a_c − g) + J_rᵀ (I α + ω × I ω)`, with the COM accelerations `a_c` and
//!   angular accelerations `α` taken by central differences of the velocities along the
//!   trajectory through (q, q̇) with acceleration a.

use glam::{DMat3, DQuat, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim::model::JointKind;
use sim::{aba, crba, forward, jacobian, kinematics, rnea, Data, Model};
use std::fmt::Write as _;

/// Number of random trees and of random states per tree.
const N_TREES: usize = 40;
const N_STATES: usize = 20;
/// Seed of the tree corpus (tree k uses `TREE_SEED + k`).
const TREE_SEED: u64 = 0x5eed_0001;

/// Identities between different recursions over the same quantities (a, c, ABA residual):
/// only round-off separates the two sides, which stays around 1e-14 relative here.
const TOL_ALGEBRAIC: f64 = 1e-10;
/// Forward errors of a solve (q̈_ABA vs q̈_CRBA, recovered accelerations, `M⁻¹ M x`): round-off
/// amplified by cond(M), which for these trees (light distal bodies, armature) reaches ~1e5.
const TOL_SOLVE: f64 = 1e-10;
/// Step of the central differences (rad, m, or s along a trajectory).
const FD_STEP: f64 = 1e-5;
/// Central differences: truncation ~ h²/6·|x'''| plus round-off ~ ε|x|/h, both ≲ 1e-9 here.
const TOL_FD: f64 = 1e-6;

// ------------------------------------------------------------------------------------------
// Random humanoid-like MJCF trees
// ------------------------------------------------------------------------------------------

/// What the generator put into the corpus, to check that every feature is exercised.
#[derive(Default, Debug, Clone)]
struct Features {
    free_root: usize,
    fixed_base: usize,
    jointed_root: usize,
    second_tree: usize,
    hinge_triple: usize,
    single_hinge: usize,
    slide: usize,
    ball: usize,
    welded: usize,
    joint_offset: usize,
    quat: usize,
    euler: usize,
    axisangle: usize,
    xyaxes: usize,
    zaxis: usize,
    geom: [usize; 5],
    fromto: usize,
    geom_mass: usize,
    geom_density: usize,
    diaginertia: usize,
    fullinertia: usize,
    armature: usize,
    damping: usize,
    stiffness: usize,
    joint_ref: usize,
    childclass: usize,
    settotalmass: usize,
    radian: usize,
    degree: usize,
}

impl Features {
    fn add(&mut self, o: &Features) {
        macro_rules! sum {
            ($($f:ident),*) => { $( self.$f += o.$f; )* };
        }
        sum!(
            free_root,
            fixed_base,
            jointed_root,
            second_tree,
            hinge_triple,
            single_hinge,
            slide,
            ball,
            welded,
            joint_offset,
            quat,
            euler,
            axisangle,
            xyaxes,
            zaxis,
            fromto,
            geom_mass,
            geom_density,
            diaginertia,
            fullinertia,
            armature,
            damping,
            stiffness,
            joint_ref,
            childclass,
            settotalmass,
            radian,
            degree
        );
        for k in 0..5 {
            self.geom[k] += o.geom[k];
        }
    }
}

struct TreeGen {
    rng: ChaCha8Rng,
    /// Angles in the file are in degrees (compiler default) or radians.
    degree: bool,
    features: Features,
    out: String,
}

const GEOM_TYPES: [&str; 5] = ["sphere", "capsule", "cylinder", "ellipsoid", "box"];
const EULER_SEQS: [&str; 8] = ["xyz", "zyx", "XYZ", "ZYX", "xYz", "zxz", "YXY", "zXy"];

#[derive(Clone, Copy, PartialEq)]
enum RootKind {
    /// `<freejoint/>`.
    FreeElement,
    /// `<joint type="free"/>`.
    FreeJoint,
    /// No joint: welded to the world.
    Fixed,
    /// Ordinary joints on the root.
    Jointed,
}

impl TreeGen {
    fn new(seed: u64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
            degree: true,
            features: Features::default(),
            out: String::new(),
        }
    }

    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.rng.random_range(lo..hi)
    }

    fn chance(&mut self, p: f64) -> bool {
        self.rng.random_bool(p)
    }

    fn normal(&mut self) -> f64 {
        normal(&mut self.rng)
    }

    fn vec3(&mut self, lo: f64, hi: f64) -> DVec3 {
        DVec3::new(
            self.uniform(lo, hi),
            self.uniform(lo, hi),
            self.uniform(lo, hi),
        )
    }

    /// A random direction scaled by a random length (the loader normalises axes).
    fn axis(&mut self) -> DVec3 {
        if self.chance(0.4) {
            let mut a = DVec3::ZERO;
            let k = self.rng.random_range(0..3);
            a[k] = if self.chance(0.8) { 1.0 } else { -1.0 };
            return a;
        }
        loop {
            let v = DVec3::new(self.normal(), self.normal(), self.normal());
            if v.length() > 0.2 {
                return v * self.uniform(0.5, 2.0);
            }
        }
    }

    /// An angle given in radians, written in the file's unit.
    fn angle(&self, rad: f64) -> f64 {
        if self.degree {
            rad.to_degrees()
        } else {
            rad
        }
    }

    /// A uniform angle in [lo, hi) rad, written in the file's unit.
    fn rand_angle(&mut self, lo: f64, hi: f64) -> f64 {
        let r = self.uniform(lo, hi);
        self.angle(r)
    }

    fn v3(v: DVec3) -> String {
        format!("{:.6} {:.6} {:.6}", v.x, v.y, v.z)
    }

    /// One of the orientation attributes, or none.
    fn orientation(&mut self) -> String {
        match self.rng.random_range(0..7) {
            0 => {
                self.features.quat += 1;
                // Deliberately not normalised: the loader normalises.
                let q = random_quat(&mut self.rng);
                let s = self.uniform(0.5, 2.0);
                format!(
                    " quat=\"{:.7} {:.7} {:.7} {:.7}\"",
                    q.w * s,
                    q.x * s,
                    q.y * s,
                    q.z * s
                )
            }
            1 => {
                self.features.euler += 1;
                let e = [
                    self.rand_angle(-3.0, 3.0),
                    self.rand_angle(-1.5, 1.5),
                    self.rand_angle(-3.0, 3.0),
                ];
                format!(" euler=\"{:.6} {:.6} {:.6}\"", e[0], e[1], e[2])
            }
            2 => {
                self.features.axisangle += 1;
                let a = self.axis();
                let ang = self.rand_angle(-3.0, 3.0);
                format!(" axisangle=\"{} {:.6}\"", Self::v3(a), ang)
            }
            3 => {
                self.features.xyaxes += 1;
                let x = self.axis();
                let mut y = self.axis();
                while x.normalize().cross(y.normalize()).length() < 0.2 {
                    y = self.axis();
                }
                format!(" xyaxes=\"{} {}\"", Self::v3(x), Self::v3(y))
            }
            4 => {
                self.features.zaxis += 1;
                let z = self.axis();
                format!(" zaxis=\"{}\"", Self::v3(z))
            }
            _ => String::new(),
        }
    }

    /// Spring, damper and rotor attributes of a joint.
    fn joint_params(&mut self) -> String {
        let mut s = String::new();
        if self.chance(0.5) {
            self.features.armature += 1;
            let _ = write!(s, " armature=\"{:.5}\"", self.uniform(0.001, 0.05));
        }
        if self.chance(0.5) {
            self.features.damping += 1;
            let _ = write!(s, " damping=\"{:.4}\"", self.uniform(0.0, 3.0));
        }
        if self.chance(0.3) {
            self.features.stiffness += 1;
            let _ = write!(s, " stiffness=\"{:.4}\"", self.uniform(0.0, 10.0));
        }
        if self.chance(0.2) {
            s.push_str(" class=\"limb\"");
        }
        s
    }

    fn joint_pos(&mut self) -> String {
        if self.chance(0.6) {
            self.features.joint_offset += 1;
            let p = self.vec3(-0.06, 0.06);
            format!(" pos=\"{}\"", Self::v3(p))
        } else {
            String::new()
        }
    }

    fn hinge(&mut self, name: &str, axis: DVec3, pos: &str) -> String {
        let mut s = format!(
            "<joint name=\"{name}\" type=\"hinge\" axis=\"{}\"{pos}",
            Self::v3(axis)
        );
        s.push_str(&self.joint_params());
        if self.chance(0.15) {
            self.features.joint_ref += 1;
            let r = self.rand_angle(-0.5, 0.5);
            let _ = write!(s, " ref=\"{r:.5}\"");
        }
        if self.chance(0.3) {
            let lo = self.rand_angle(-2.0, -0.1);
            let hi = self.rand_angle(0.1, 2.0);
            let _ = write!(s, " range=\"{lo:.4} {hi:.4}\"");
        }
        s.push_str("/>");
        s
    }

    fn slide(&mut self, name: &str) -> String {
        self.features.slide += 1;
        let axis = self.axis();
        let pos = self.joint_pos();
        let mut s = format!(
            "<joint name=\"{name}\" type=\"slide\" axis=\"{}\"{pos}",
            Self::v3(axis)
        );
        s.push_str(&self.joint_params());
        if self.chance(0.15) {
            self.features.joint_ref += 1;
            let _ = write!(s, " ref=\"{:.4}\"", self.uniform(-0.1, 0.1));
        }
        if self.chance(0.3) {
            let _ = write!(s, " range=\"-0.3 0.3\" limited=\"true\"");
        }
        s.push_str("/>");
        s
    }

    /// The joints of a non-root body.
    fn joints(&mut self, body: usize) -> Vec<String> {
        let r: f64 = self.uniform(0.0, 1.0);
        if r < 0.3 {
            self.features.hinge_triple += 1;
            let pos = self.joint_pos();
            let mut axes = [DVec3::X, DVec3::Y, DVec3::Z];
            if self.chance(0.5) {
                for a in &mut axes {
                    *a = self.axis();
                }
            } else {
                let k = self.rng.random_range(0..3);
                axes.swap(0, k);
            }
            // Sometimes each hinge of the triple has its own anchor.
            let per_joint_pos = self.chance(0.2);
            (0..3)
                .map(|k| {
                    let p = if per_joint_pos {
                        self.joint_pos()
                    } else {
                        pos.clone()
                    };
                    self.hinge(&format!("j{body}_{k}"), axes[k], &p)
                })
                .collect()
        } else if r < 0.58 {
            self.features.single_hinge += 1;
            let axis = self.axis();
            let pos = self.joint_pos();
            vec![self.hinge(&format!("j{body}"), axis, &pos)]
        } else if r < 0.73 {
            // A ball joint alone in its body, as MuJoCo humanoids use it.
            self.features.ball += 1;
            let pos = self.joint_pos();
            let mut s = format!("<joint name=\"j{body}\" type=\"ball\"{pos}");
            s.push_str(&self.joint_params());
            if self.chance(0.3) {
                let _ = write!(s, " range=\"0 {:.4}\"", self.angle(1.2));
            }
            s.push_str("/>");
            vec![s]
        } else if r < 0.83 {
            vec![self.slide(&format!("j{body}"))]
        } else if r < 0.9 {
            // A slide then a hinge (a prismatic-revolute pair).
            self.features.single_hinge += 1;
            let a = self.slide(&format!("j{body}_s"));
            let axis = self.axis();
            let pos = self.joint_pos();
            vec![a, self.hinge(&format!("j{body}_h"), axis, &pos)]
        } else {
            self.features.welded += 1;
            Vec::new()
        }
    }

    fn geom(&mut self) -> String {
        let t = self.rng.random_range(0..5);
        self.features.geom[t] += 1;
        let ty = GEOM_TYPES[t];
        let mut s = format!("<geom type=\"{ty}\"");
        let use_fromto = t != 0 && self.chance(0.4);
        if use_fromto {
            self.features.fromto += 1;
            let from = self.vec3(-0.08, 0.08);
            let dir = self.axis().normalize();
            let to = from + dir * self.uniform(0.08, 0.3);
            let size = match ty {
                "capsule" | "cylinder" => format!("{:.4}", self.uniform(0.02, 0.06)),
                _ => format!(
                    "{:.4} {:.4}",
                    self.uniform(0.02, 0.08),
                    self.uniform(0.02, 0.08)
                ),
            };
            let _ = write!(
                s,
                " fromto=\"{} {}\" size=\"{size}\"",
                Self::v3(from),
                Self::v3(to)
            );
        } else {
            let size = match ty {
                "sphere" => format!("{:.4}", self.uniform(0.03, 0.12)),
                "capsule" | "cylinder" => {
                    format!(
                        "{:.4} {:.4}",
                        self.uniform(0.02, 0.06),
                        self.uniform(0.04, 0.15)
                    )
                }
                _ => {
                    let v = self.vec3(0.02, 0.12);
                    Self::v3(v)
                }
            };
            let _ = write!(s, " size=\"{size}\"");
            if self.chance(0.7) {
                let p = self.vec3(-0.1, 0.1);
                let _ = write!(s, " pos=\"{}\"", Self::v3(p));
            }
            s.push_str(&self.orientation());
        }
        if self.chance(0.3) {
            self.features.geom_mass += 1;
            let _ = write!(s, " mass=\"{:.4}\"", self.uniform(0.2, 4.0));
        } else if self.chance(0.5) {
            self.features.geom_density += 1;
            let _ = write!(s, " density=\"{:.2}\"", self.uniform(300.0, 3000.0));
        }
        s.push_str("/>");
        s
    }

    /// An explicit `<inertial>` (positive definite, physically plausible moments).
    fn inertial(&mut self) -> String {
        let mass = self.uniform(0.3, 5.0);
        let dims = self.vec3(0.05, 0.4);
        let diag = DVec3::new(
            dims.y * dims.y + dims.z * dims.z,
            dims.x * dims.x + dims.z * dims.z,
            dims.x * dims.x + dims.y * dims.y,
        ) * (mass / 12.0);
        let pos = self.vec3(-0.05, 0.05);
        if self.chance(0.5) {
            self.features.diaginertia += 1;
            let orient = self.orientation();
            format!(
                "<inertial pos=\"{}\" mass=\"{mass:.5}\" diaginertia=\"{:.8} {:.8} {:.8}\"{orient}/>",
                Self::v3(pos),
                diag.x,
                diag.y,
                diag.z
            )
        } else {
            self.features.fullinertia += 1;
            let r = DMat3::from_quat(random_quat(&mut self.rng));
            let i = r * DMat3::from_diagonal(diag) * r.transpose();
            format!(
                "<inertial pos=\"{}\" mass=\"{mass:.5}\" fullinertia=\"{:e} {:e} {:e} {:e} {:e} {:e}\"/>",
                Self::v3(pos),
                i.x_axis.x,
                i.y_axis.y,
                i.z_axis.z,
                i.y_axis.x,
                i.z_axis.x,
                i.z_axis.y
            )
        }
    }

    /// Parent of each body of one tree (body 0 is its root): mostly chains (limbs) that branch
    /// at a few bodies (pelvis, chest), at most 3 children per body.
    fn plan(&mut self, n: usize) -> Vec<Vec<usize>> {
        let mut children: Vec<Vec<usize>> = vec![Vec::new(); n];
        for k in 1..n {
            let extend = k > 1 && children[k - 1].len() < 2 && self.chance(0.6);
            let parent = if extend {
                k - 1
            } else {
                // Branch: prefer the first bodies (pelvis, chest), like a humanoid.
                loop {
                    let j = if self.chance(0.6) {
                        self.rng.random_range(0..k.min(3))
                    } else {
                        self.rng.random_range(0..k)
                    };
                    if children[j].len() < 3 {
                        break j;
                    }
                }
            };
            children[parent].push(k);
        }
        children
    }

    fn body(
        &mut self,
        prefix: &str,
        k: usize,
        children: &[Vec<usize>],
        root: Option<RootKind>,
        depth: usize,
    ) {
        let indent = "  ".repeat(depth + 2);
        let pos = if root.is_some() {
            DVec3::new(0.0, 0.0, 1.0) + self.vec3(-0.2, 0.2)
        } else {
            self.vec3(-0.25, 0.25)
        };
        let mut head = format!("<body name=\"{prefix}{k}\" pos=\"{}\"", Self::v3(pos));
        head.push_str(&self.orientation());
        if self.chance(0.15) {
            self.features.childclass += 1;
            head.push_str(" childclass=\"limb\"");
        }
        let _ = writeln!(self.out, "{indent}{head}>");
        let name = format!("{prefix}{k}");
        let joints = match root {
            Some(RootKind::FreeElement) => vec![format!("<freejoint name=\"{name}_free\"/>")],
            Some(RootKind::FreeJoint) => {
                // The main class gives joints damping and armature, which the loader (unlike
                // MuJoCo) refuses on a free joint (so does \"limb\" with stiffness): override them with zeros.
                vec![format!(
                    "<joint name=\"{name}_free\" type=\"free\" damping=\"0\" armature=\"0\" stiffness=\"0\"/>"
                )]
            }
            Some(RootKind::Fixed) => Vec::new(),
            Some(RootKind::Jointed) | None => {
                let mut j = self.joints(k);
                // Body names are unique across trees; joint names too.
                for s in &mut j {
                    *s = s.replacen("name=\"j", &format!("name=\"{prefix}j"), 1);
                }
                j
            }
        };
        for j in &joints {
            let _ = writeln!(self.out, "{indent}  {j}");
        }
        if self.chance(0.25) {
            let s = self.inertial();
            let _ = writeln!(self.out, "{indent}  {s}");
        }
        let ngeom = self.rng.random_range(1..=3);
        for _ in 0..ngeom {
            let g = self.geom();
            let _ = writeln!(self.out, "{indent}  {g}");
        }
        for &c in &children[k] {
            self.body(prefix, c, children, None, depth + 1);
        }
        let _ = writeln!(self.out, "{indent}</body>");
    }

    /// One random model: MJCF text and the features it uses.
    fn model(mut self) -> (String, Features) {
        self.degree = self.chance(0.5);
        if self.degree {
            self.features.degree += 1;
        } else {
            self.features.radian += 1;
        }
        let seq = EULER_SEQS[self.rng.random_range(0..EULER_SEQS.len())];
        let mut compiler = format!(
            "<compiler angle=\"{}\" eulerseq=\"{seq}\"",
            if self.degree { "degree" } else { "radian" }
        );
        if self.chance(0.2) {
            self.features.settotalmass += 1;
            let _ = write!(
                compiler,
                " settotalmass=\"{:.3}\"",
                self.uniform(20.0, 80.0)
            );
        }
        compiler.push_str("/>");
        let gravity = if self.chance(0.7) {
            DVec3::new(0.0, 0.0, -9.81)
        } else {
            self.vec3(-10.0, 10.0)
        };
        let default = format!(
            "  <default>\n    <joint armature=\"{:.4}\" damping=\"{:.3}\"/>\n    <geom density=\"{:.1}\"/>\n    <default class=\"limb\">\n      <joint stiffness=\"{:.3}\" armature=\"{:.4}\"/>\n      <geom density=\"{:.1}\"/>\n    </default>\n  </default>\n",
            self.uniform(0.0, 0.02),
            self.uniform(0.0, 1.0),
            self.uniform(500.0, 1500.0),
            self.uniform(0.0, 5.0),
            self.uniform(0.001, 0.03),
            self.uniform(500.0, 1500.0),
        );
        let _ = write!(
            self.out,
            "<mujoco model=\"random\">\n  {compiler}\n  <option timestep=\"0.002\" gravity=\"{}\"/>\n{default}  <worldbody>\n    <geom name=\"floor\" type=\"plane\" size=\"10 10 0.1\"/>\n",
            Self::v3(gravity)
        );
        let n = self.rng.random_range(5..=20);
        let root = match self.rng.random_range(0..10) {
            0..=4 => {
                self.features.free_root += 1;
                if self.chance(0.5) {
                    RootKind::FreeElement
                } else {
                    RootKind::FreeJoint
                }
            }
            5..=7 => {
                self.features.fixed_base += 1;
                RootKind::Fixed
            }
            _ => {
                self.features.jointed_root += 1;
                RootKind::Jointed
            }
        };
        let children = self.plan(n);
        self.body("b", 0, &children, Some(root), 0);
        if self.chance(0.25) {
            // A second, small tree beside the humanoid (a prop on a hinge or a free body).
            self.features.second_tree += 1;
            let m = self.rng.random_range(1..=3);
            let children = self.plan(m);
            let root = if self.chance(0.5) {
                RootKind::FreeElement
            } else {
                RootKind::Jointed
            };
            self.body("p", 0, &children, Some(root), 0);
        }
        self.out.push_str("  </worldbody>\n</mujoco>\n");
        (self.out, self.features)
    }
}

/// A standard normal sample (Box–Muller).
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// A uniformly random unit quaternion (normalised Gaussian 4-vector).
fn random_quat(rng: &mut ChaCha8Rng) -> DQuat {
    loop {
        let v = [normal(rng), normal(rng), normal(rng), normal(rng)];
        let q = DQuat::from_xyzw(v[1], v[2], v[3], v[0]);
        let n = q.length();
        if n > 1e-3 {
            return q / n;
        }
    }
}

struct Case {
    tree: usize,
    xml: String,
    model: Model,
}

fn corpus() -> Vec<Case> {
    (0..N_TREES)
        .map(|tree| {
            let (xml, _) = TreeGen::new(TREE_SEED + tree as u64).model();
            let model = sim::mjcf::load_str(&xml, &format!("random{tree}.xml"), None)
                .unwrap_or_else(|e| panic!("random tree {tree} does not load: {e}\n{xml}"));
            Case { tree, xml, model }
        })
        .collect()
}

/// A random state: unit quaternions, hinge angles in [−π, π], slides in ±0.3 m, q̇ ~ N(0, 1).
fn random_state(model: &Model, rng: &mut ChaCha8Rng) -> (Vec<f64>, Vec<f64>) {
    let mut q = model.qpos0.clone();
    for j in &model.joints {
        let a = j.qpos_adr;
        match j.kind {
            JointKind::Free => {
                for k in 0..3 {
                    q[a + k] = normal(rng);
                }
                put_quat(&mut q, a + 3, random_quat(rng));
            }
            JointKind::Ball => put_quat(&mut q, a, random_quat(rng)),
            JointKind::Hinge => {
                q[a] = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI)
            }
            JointKind::Slide => q[a] = rng.random_range(-0.3..0.3),
        }
    }
    let qd = (0..model.nv).map(|_| normal(rng)).collect();
    (q, qd)
}

/// Runs `check` on every (tree, state) pair with a state RNG seeded per tree and test.
fn for_each_state(
    salt: u64,
    mut check: impl FnMut(&Case, usize, &mut Data, &[f64], &[f64], &mut ChaCha8Rng),
) {
    for case in corpus() {
        let mut rng =
            ChaCha8Rng::seed_from_u64(salt ^ (case.tree as u64).wrapping_mul(0x9e37_79b9));
        let mut data = Data::new(&case.model);
        for s in 0..N_STATES {
            let (q, qd) = random_state(&case.model, &mut rng);
            data.set_state(&q, &qd).unwrap();
            check(&case, s, &mut data, &q, &qd, &mut rng);
        }
    }
}

// ------------------------------------------------------------------------------------------
// Small helpers
// ------------------------------------------------------------------------------------------

fn put_quat(q: &mut [f64], adr: usize, r: DQuat) {
    q[adr] = r.w;
    q[adr + 1] = r.x;
    q[adr + 2] = r.y;
    q[adr + 3] = r.z;
}

fn get_quat(q: &[f64], adr: usize) -> DQuat {
    DQuat::from_xyzw(q[adr + 1], q[adr + 2], q[adr + 3], q[adr]).normalize()
}

/// `q ⊕ h v`: moves `q` for time `h` at constant generalized velocity `v` (free joint:
/// world-frame translation, body-frame rotation; ball: child-frame rotation; both on SO(3)).
fn integrate(model: &Model, q: &[f64], v: &[f64], h: f64) -> Vec<f64> {
    let mut out = q.to_vec();
    for j in &model.joints {
        let (a, d) = (j.qpos_adr, j.dof_adr);
        match j.kind {
            JointKind::Free => {
                for k in 0..3 {
                    out[a + k] += h * v[d + k];
                }
                let w = DVec3::new(v[d + 3], v[d + 4], v[d + 5]);
                let r = get_quat(q, a + 3) * DQuat::from_scaled_axis(w * h);
                put_quat(&mut out, a + 3, r.normalize());
            }
            JointKind::Ball => {
                let w = DVec3::new(v[d], v[d + 1], v[d + 2]);
                let r = get_quat(q, a) * DQuat::from_scaled_axis(w * h);
                put_quat(&mut out, a, r.normalize());
            }
            JointKind::Hinge | JointKind::Slide => out[a] += h * v[d],
        }
    }
    out
}

/// Rotation vector of the world-frame rotation taking `r0` to `r1` (`r1 r0⁻¹`).
fn rotation_between(r1: DQuat, r0: DQuat) -> DVec3 {
    let mut d = r1 * r0.conjugate();
    if d.w < 0.0 {
        d = -d;
    }
    d.to_scaled_axis()
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

/// max|a − b| / max(1, max|b|).
fn rel(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    let diff = a
        .iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
    diff / max_abs(b).max(1.0)
}

fn mat_vec(m: &[f64], x: &[f64]) -> Vec<f64> {
    let n = x.len();
    (0..n)
        .map(|i| (0..n).map(|j| m[i * n + j] * x[j]).sum())
        .collect()
}

fn randn_vec(rng: &mut ChaCha8Rng, n: usize, scale: f64) -> Vec<f64> {
    (0..n).map(|_| scale * normal(rng)).collect()
}

/// Kinematics, velocities and passive forces at the state already in `data`.
fn stages(model: &Model, data: &mut Data) {
    forward::position_velocity(model, data);
}

fn fk_at(model: &Model, data: &mut Data, q: &[f64]) {
    data.q.copy_from_slice(q);
    kinematics::forward_kinematics(model, data);
}

/// Dense Cholesky; false if a pivot is not positive.
fn dense_cholesky_ok(m: &[f64], n: usize) -> bool {
    let mut l = vec![0.0; n * n];
    for j in 0..n {
        let mut d = m[j * n + j];
        for k in 0..j {
            d -= l[j * n + k] * l[j * n + k];
        }
        if d.is_nan() || d <= 0.0 {
            return false;
        }
        let d = d.sqrt();
        l[j * n + j] = d;
        for i in j + 1..n {
            let mut s = m[i * n + j];
            for k in 0..j {
                s -= l[i * n + k] * l[j * n + k];
            }
            l[i * n + j] = s / d;
        }
    }
    true
}

/// Worst error seen by a check, with where it happened.
#[derive(Default)]
struct Worst {
    value: f64,
    at: String,
}

impl Worst {
    fn see(&mut self, e: f64, case: &Case, state: usize) {
        assert!(
            e.is_finite(),
            "non-finite error in tree {} state {state}",
            case.tree
        );
        if e > self.value {
            self.value = e;
            self.at = format!("tree {} state {state}", case.tree);
        }
    }

    fn check(&self, name: &str, tol: f64) {
        println!(
            "{name}: worst {:.3e} ({}), tolerance {tol:e}",
            self.value, self.at
        );
        assert!(
            self.value <= tol,
            "{name}: error {:.3e} at {} exceeds {tol:e}",
            self.value,
            self.at
        );
    }
}

fn check_or_dump(ok: bool, case: &Case, state: usize, what: impl FnOnce() -> String) {
    if !ok {
        panic!(
            "tree {} state {state}: {}\nmodel:\n{}",
            case.tree,
            what(),
            case.xml
        );
    }
}

// ------------------------------------------------------------------------------------------
// Tests
// ------------------------------------------------------------------------------------------

/// The generator really produces the features the other tests claim to cover, and the trees
/// have the announced sizes.
#[test]
fn corpus_covers_every_feature() {
    let mut total = Features::default();
    let mut kinds = [0usize; 4];
    for tree in 0..N_TREES {
        let (xml, f) = TreeGen::new(TREE_SEED + tree as u64).model();
        total.add(&f);
        let model = sim::mjcf::load_str(&xml, "random.xml", None).unwrap();
        let n_main = model
            .bodies
            .iter()
            .filter(|b| b.name.starts_with('b'))
            .count();
        assert!((5..=20).contains(&n_main), "tree {tree}: {n_main} bodies");
        for j in &model.joints {
            kinds[j.kind as usize] += 1;
        }
        for b in &model.bodies[1..] {
            assert!(b.mass > 0.0, "tree {tree}: body {} has no mass", b.name);
        }
        // Ball joints are alone in their body.
        for j in &model.joints {
            if j.kind == JointKind::Ball {
                assert_eq!(model.bodies[j.body].joint_num, 1);
            }
        }
    }
    println!("{total:#?}\njoint kinds (free, ball, slide, hinge): {kinds:?}");
    let f = &total;
    for (name, count) in [
        ("free root", f.free_root),
        ("fixed base", f.fixed_base),
        ("jointed root", f.jointed_root),
        ("second tree", f.second_tree),
        ("hinge triple", f.hinge_triple),
        ("single hinge", f.single_hinge),
        ("slide", f.slide),
        ("ball", f.ball),
        ("welded body", f.welded),
        ("joint offset", f.joint_offset),
        ("quat", f.quat),
        ("euler", f.euler),
        ("axisangle", f.axisangle),
        ("xyaxes", f.xyaxes),
        ("zaxis", f.zaxis),
        ("sphere", f.geom[0]),
        ("capsule", f.geom[1]),
        ("cylinder", f.geom[2]),
        ("ellipsoid", f.geom[3]),
        ("box", f.geom[4]),
        ("fromto", f.fromto),
        ("geom mass", f.geom_mass),
        ("geom density", f.geom_density),
        ("diaginertia", f.diaginertia),
        ("fullinertia", f.fullinertia),
        ("armature", f.armature),
        ("damping", f.damping),
        ("stiffness", f.stiffness),
        ("ref", f.joint_ref),
        ("childclass", f.childclass),
        ("settotalmass", f.settotalmass),
        ("radian", f.radian),
        ("degree", f.degree),
    ] {
        assert!(count >= 2, "feature '{name}' appears only {count} times");
    }
    assert!(kinds.iter().all(|&k| k >= 5), "joint kinds {kinds:?}");
}

/// (a) CRBA and RNEA agree: `M a + C = RNEA(q, q̇, a) + armature·a`.
#[test]
fn crba_times_acceleration_plus_bias_is_rnea() {
    let mut worst = Worst::default();
    let mut worst_bias = Worst::default();
    for_each_state(1, |case, s, data, _q, _qd, rng| {
        let m = &case.model;
        let nv = m.nv;
        stages(m, data);
        crba::mass_matrix(m, data);
        let mut c = vec![0.0; nv];
        rnea::inverse_dynamics(m, data, None, true, &mut c);
        rnea::compute_bias(m, data);
        worst_bias.see(rel(&data.qfrc_bias, &c), case, s);
        let a = randn_vec(rng, nv, 1.0);
        let mut tau = vec![0.0; nv];
        rnea::inverse_dynamics(m, data, Some(&a), true, &mut tau);
        let lhs: Vec<f64> = mat_vec(&data.qm, &a)
            .iter()
            .zip(&c)
            .map(|(x, y)| x + y)
            .collect();
        let rhs: Vec<f64> = (0..nv).map(|i| tau[i] + m.dof_armature[i] * a[i]).collect();
        worst.see(rel(&lhs, &rhs), case, s);
        // Without gravity the same identity holds with the gravity-free bias.
        rnea::inverse_dynamics(m, data, None, false, &mut c);
        rnea::inverse_dynamics(m, data, Some(&a), false, &mut tau);
        let lhs: Vec<f64> = mat_vec(&data.qm, &a)
            .iter()
            .zip(&c)
            .map(|(x, y)| x + y)
            .collect();
        let rhs: Vec<f64> = (0..nv).map(|i| tau[i] + m.dof_armature[i] * a[i]).collect();
        worst.see(rel(&lhs, &rhs), case, s);
    });
    worst.check("M a + C vs RNEA(a) + armature a", TOL_ALGEBRAIC);
    worst_bias.check("compute_bias vs RNEA(q, qd, 0)", TOL_ALGEBRAIC);
}

/// (b) ABA solves `M q̈ + C = τ` and agrees with CRBA + `Lᵀ D L`.
#[test]
fn aba_inverts_inverse_dynamics() {
    let mut residual = Worst::default();
    let mut vs_crba = Worst::default();
    let mut recovered = Worst::default();
    for_each_state(2, |case, s, data, _q, _qd, rng| {
        let m = &case.model;
        let nv = m.nv;
        let tau = randn_vec(rng, nv, 5.0);
        data.qfrc_applied.copy_from_slice(&tau);
        forward::forward_dynamics_aba(m, data);
        let qacc_aba = data.qacc.clone();
        let total: Vec<f64> = (0..nv).map(|i| tau[i] + data.qfrc_passive[i]).collect();
        let ok = forward::forward_dynamics_crba(m, data);
        check_or_dump(ok, case, s, || "M not positive definite".into());
        let qacc_crba = data.qacc.clone();
        // Residual with M and C from CRBA/RNEA (filled by forward_dynamics_crba).
        let lhs: Vec<f64> = mat_vec(&data.qm, &qacc_aba)
            .iter()
            .zip(&data.qfrc_bias)
            .map(|(x, y)| x + y)
            .collect();
        residual.see(rel(&lhs, &total), case, s);
        vs_crba.see(rel(&qacc_aba, &qacc_crba), case, s);

        // ABA driven by the force that produces a known acceleration returns it.
        let a = randn_vec(rng, nv, 1.0);
        let mut tau_a = vec![0.0; nv];
        rnea::inverse_dynamics(m, data, Some(&a), true, &mut tau_a);
        for i in 0..nv {
            tau_a[i] += m.dof_armature[i] * a[i];
        }
        aba::forward_dynamics(m, data, &tau_a);
        recovered.see(rel(&data.qacc, &a), case, s);
        data.qfrc_applied.fill(0.0);
    });
    residual.check("ABA residual M qacc + C - tau", TOL_ALGEBRAIC);
    vs_crba.check("qacc ABA vs CRBA", TOL_SOLVE);
    recovered.check("ABA(RNEA(a) + armature a) vs a", TOL_SOLVE);
}

/// (c) M is symmetric, tree-sparse, positive definite, factorises, solves, and equals the sum
/// of the bodies' Jacobian-projected inertias plus armature.
#[test]
fn mass_matrix_is_symmetric_positive_definite_and_solves() {
    let mut asym = Worst::default();
    let mut rebuild = Worst::default();
    let mut solve = Worst::default();
    let mut from_jac = Worst::default();
    for_each_state(3, |case, s, data, _q, _qd, rng| {
        let m = &case.model;
        let nv = m.nv;
        stages(m, data);
        crba::mass_matrix(m, data);
        let qm = data.qm.clone();
        let scale = max_abs(&qm).max(1.0);
        for i in 0..nv {
            for j in 0..nv {
                asym.see((qm[i * nv + j] - qm[j * nv + i]).abs() / scale, case, s);
                let related = m.dof_is_ancestor(i, j) || m.dof_is_ancestor(j, i);
                check_or_dump(related || qm[i * nv + j] == 0.0, case, s, || {
                    format!(
                        "M[{i}][{j}] = {} for dofs on different branches",
                        qm[i * nv + j]
                    )
                });
            }
        }
        check_or_dump(dense_cholesky_ok(&qm, nv), case, s, || {
            "dense Cholesky of M fails".into()
        });
        let ok = crba::factor_mass_matrix(m, data);
        check_or_dump(ok, case, s, || "factor_mass_matrix returned false".into());
        // Rebuild M = Lᵀ D L from the factors (L unit lower, strictly-lower part in qld).
        let mut l = vec![0.0; nv * nv];
        for k in 0..nv {
            l[k * nv + k] = 1.0;
            for i in 0..k {
                if m.dof_is_ancestor(i, k) {
                    l[k * nv + i] = crba::factor_entry(m, &data.qld, k, i);
                }
            }
        }
        let mut ltdl = vec![0.0; nv * nv];
        for i in 0..nv {
            for j in 0..nv {
                ltdl[i * nv + j] = (0..nv)
                    .map(|k| l[k * nv + i] * data.qld_diag[k] * l[k * nv + j])
                    .sum();
            }
        }
        rebuild.see(rel(&ltdl, &qm), case, s);
        let x = randn_vec(rng, nv, 1.0);
        let mut b = mat_vec(&qm, &x);
        crba::solve_mass_matrix(m, data, &mut b);
        solve.see(rel(&b, &x), case, s);

        // M − diag(armature) = Σ_b m J_pᵀ J_p + J_rᵀ I_w J_r (J_p at the COM).
        let mut sum = vec![0.0; nv * nv];
        let mut jl = vec![DVec3::ZERO; nv];
        let mut ja = vec![DVec3::ZERO; nv];
        for b in 1..m.nbody() {
            let body = &m.bodies[b];
            jacobian::point_jacobian(m, data, b, data.xipos[b], &mut jl, &mut ja);
            let r = data.xmat[b];
            let iw = r * body.inertia * r.transpose();
            for i in 0..nv {
                for j in 0..nv {
                    sum[i * nv + j] += body.mass * jl[i].dot(jl[j]) + ja[i].dot(iw * ja[j]);
                }
            }
        }
        for i in 0..nv {
            sum[i * nv + i] += m.dof_armature[i];
        }
        from_jac.see(rel(&sum, &qm), case, s);
    });
    asym.check("M asymmetry", 1e-14);
    rebuild.check("L^T D L vs M", TOL_ALGEBRAIC);
    solve.check("solve(M x) vs x", TOL_SOLVE);
    from_jac.check("M vs sum of J^T M_b J", TOL_ALGEBRAIC);
}

/// (d) Point Jacobians equal central differences of FK, dof by dof.
#[test]
fn point_jacobians_match_finite_differences() {
    let mut lin = Worst::default();
    let mut ang = Worst::default();
    for_each_state(4, |case, s, data, q, _qd, rng| {
        let m = &case.model;
        let nv = m.nv;
        let nb = m.nbody();
        // A point fixed in each body (body frame), away from its origin.
        let offsets: Vec<DVec3> = (0..nb)
            .map(|_| {
                DVec3::new(
                    rng.random_range(-0.2..0.2),
                    rng.random_range(-0.2..0.2),
                    rng.random_range(-0.2..0.2),
                )
            })
            .collect();
        fk_at(m, data, q);
        let mut jl = vec![vec![DVec3::ZERO; nv]; nb];
        let mut ja = vec![vec![DVec3::ZERO; nv]; nb];
        for b in 1..nb {
            let p = data.xpos[b] + data.xmat[b] * offsets[b];
            jacobian::point_jacobian(m, data, b, p, &mut jl[b], &mut ja[b]);
        }
        let mut e = vec![0.0; nv];
        for i in 0..nv {
            e.fill(0.0);
            e[i] = 1.0;
            let qp = integrate(m, q, &e, FD_STEP);
            let qm = integrate(m, q, &e, -FD_STEP);
            fk_at(m, data, &qp);
            let pos_p: Vec<DVec3> = (0..nb)
                .map(|b| data.xpos[b] + data.xmat[b] * offsets[b])
                .collect();
            let rot_p = data.xquat.clone();
            fk_at(m, data, &qm);
            for b in 1..nb {
                let pos_m = data.xpos[b] + data.xmat[b] * offsets[b];
                let v_fd = (pos_p[b] - pos_m) / (2.0 * FD_STEP);
                let w_fd = rotation_between(rot_p[b], data.xquat[b]) / (2.0 * FD_STEP);
                lin.see(rel(&v_fd.to_array(), &jl[b][i].to_array()), case, s);
                ang.see(rel(&w_fd.to_array(), &ja[b][i].to_array()), case, s);
            }
        }
    });
    lin.check("linear point Jacobian vs FD", TOL_FD);
    ang.check("angular Jacobian vs FD", TOL_FD);
}

/// (e) Link velocities and kinetic energy from differenced FK poses.
#[test]
fn velocities_and_kinetic_energy_match_differenced_poses() {
    let mut vel = Worst::default();
    let mut energy = Worst::default();
    for_each_state(5, |case, s, data, q, qd, _rng| {
        let m = &case.model;
        let nv = m.nv;
        let nb = m.nbody();
        stages(m, data);
        crba::mass_matrix(m, data);
        let mut t_mass_matrix = 0.0;
        for i in 0..nv {
            for j in 0..nv {
                let arm = if i == j { m.dof_armature[i] } else { 0.0 };
                t_mass_matrix += 0.5 * qd[i] * (data.qm[i * nv + j] - arm) * qd[j];
            }
        }
        let xipos = data.xipos.clone();
        let xmat = data.xmat.clone();
        let cvel: Vec<(DVec3, DVec3)> = (0..nb)
            .map(|b| match m.bodies[b].motion_dof {
                Some(d) => (data.cvel[d].velocity_at(xipos[b]), data.cvel[d].ang),
                None => (DVec3::ZERO, DVec3::ZERO),
            })
            .collect();
        let qp = integrate(m, q, qd, FD_STEP);
        let qm = integrate(m, q, qd, -FD_STEP);
        fk_at(m, data, &qp);
        let com_p = data.xipos.clone();
        let rot_p = data.xquat.clone();
        fk_at(m, data, &qm);
        let mut t_poses = 0.0;
        for b in 1..nb {
            let v = (com_p[b] - data.xipos[b]) / (2.0 * FD_STEP);
            let w = rotation_between(rot_p[b], data.xquat[b]) / (2.0 * FD_STEP);
            vel.see(
                rel(
                    &[v, w].map(|x| x.to_array()).concat(),
                    &[cvel[b].0, cvel[b].1].map(|x| x.to_array()).concat(),
                ),
                case,
                s,
            );
            let body = &m.bodies[b];
            let iw = xmat[b] * body.inertia * xmat[b].transpose();
            t_poses += 0.5 * (body.mass * v.length_squared() + w.dot(iw * w));
        }
        energy.see(rel(&[t_mass_matrix], &[t_poses]), case, s);
    });
    vel.check("cvel at COM vs differenced poses", TOL_FD);
    energy.check("kinetic energy from M vs from poses", TOL_FD);
}

/// (f) RNEA equals Newton–Euler assembled per body with differenced accelerations.
#[test]
fn rnea_matches_newton_euler_with_differenced_accelerations() {
    let mut worst = Worst::default();
    for_each_state(6, |case, s, data, q, qd, rng| {
        let m = &case.model;
        let nv = m.nv;
        let nb = m.nbody();
        let a = randn_vec(rng, nv, 1.0);
        stages(m, data);
        let mut tau = vec![0.0; nv];
        rnea::inverse_dynamics(m, data, Some(&a), true, &mut tau);

        // COM velocity and angular velocity of every body at a state, from the Jacobians.
        let mut jl = vec![DVec3::ZERO; nv];
        let mut ja = vec![DVec3::ZERO; nv];
        let mut body_velocities = |data: &mut Data, q: &[f64], v: &[f64]| -> Vec<(DVec3, DVec3)> {
            fk_at(m, data, q);
            (0..nb)
                .map(|b| {
                    jacobian::point_jacobian(m, data, b, data.xipos[b], &mut jl, &mut ja);
                    let vc = (0..nv).map(|i| jl[i] * v[i]).sum::<DVec3>();
                    let w = (0..nv).map(|i| ja[i] * v[i]).sum::<DVec3>();
                    (vc, w)
                })
                .collect()
        };
        let h = FD_STEP;
        let qd_p: Vec<f64> = (0..nv).map(|i| qd[i] + h * a[i]).collect();
        let qd_m: Vec<f64> = (0..nv).map(|i| qd[i] - h * a[i]).collect();
        let vel_p = body_velocities(data, &integrate(m, q, qd, h), &qd_p);
        let vel_m = body_velocities(data, &integrate(m, q, qd, -h), &qd_m);
        let vel_0 = body_velocities(data, q, qd);

        // τ = Σ_b J_pᵀ m (a_c − g) + J_rᵀ (I α + ω × I ω), everything at (q, q̇).
        let mut tau_ne = vec![0.0; nv];
        for b in 1..nb {
            let body = &m.bodies[b];
            let acc = (vel_p[b].0 - vel_m[b].0) / (2.0 * h);
            let alpha = (vel_p[b].1 - vel_m[b].1) / (2.0 * h);
            let w = vel_0[b].1;
            let iw = data.xmat[b] * body.inertia * data.xmat[b].transpose();
            let force = (acc - m.opt.gravity) * body.mass;
            let moment = iw * alpha + w.cross(iw * w);
            jacobian::point_jacobian(m, data, b, data.xipos[b], &mut jl, &mut ja);
            for i in 0..nv {
                tau_ne[i] += jl[i].dot(force) + ja[i].dot(moment);
            }
        }
        worst.see(rel(&tau, &tau_ne), case, s);
    });
    worst.check("RNEA vs Newton-Euler with FD accelerations", TOL_FD);
}
