//! MJCF loader for the subset of MuJoCo's format that humanoid models use.
//!
//! Read: `compiler` (angle, eulerseq, inertiafromgeom, autolimits, settotalmass), `option`
//! (timestep, gravity), nested `default` classes with `class`/`childclass`, `body`, `joint`,
//! `freejoint`, `geom` (plane, sphere, capsule, cylinder, ellipsoid, box), `inertial`,
//! `actuator` (`motor`, `position`), `contact/exclude`, and `include`. Visual-only elements and
//! tendons are skipped with a logged warning; anything else is an error that names the file,
//! line, element and attribute.
//!
//! Limits, each an error naming where it was crossed: files are read only when they are
//! regular files of at most [`MAX_FILE_BYTES`] ([`MAX_TOTAL_BYTES`] with all includes);
//! elements nest at most [`MAX_ELEMENT_DEPTH`] deep; a model has at most [`MAX_BODIES`] bodies,
//! [`MAX_JOINTS`] joints, [`MAX_DOFS`] dofs, [`MAX_GEOMS`] geoms and [`MAX_ACTUATORS`]
//! actuators.

mod attrs;
pub mod error;
mod inertia;
mod orient;
mod xml;

pub use error::MjcfError;
pub use inertia::{principal_inertia, volume};
pub use xml::{MAX_ELEMENT_DEPTH, MAX_FILE_BYTES, MAX_TOTAL_BYTES};

/// Most bodies (the world not counted) a model may have. A `Data` holds per-body and
/// per-dof work arrays (Jacobians, the mass matrix' ancestor rows) that grow with
/// bodies × dofs: a model of about 2,000 dofs took 1.7 GB before it had stepped once. Humanoids
/// have 15–60 bodies; the limits leave room for many more, and a model beyond them is refused
/// naming the element that crossed the limit.
pub const MAX_BODIES: usize = 512;

/// Most joints a model may have (see [`MAX_BODIES`]).
pub const MAX_JOINTS: usize = 512;

/// Most degrees of freedom (`nv`) a model may have (see [`MAX_BODIES`]).
pub const MAX_DOFS: usize = 512;

/// Most geoms a model may have (collision pairs grow with their square).
pub const MAX_GEOMS: usize = 4096;

/// Most actuators a model may have.
pub const MAX_ACTUATORS: usize = 512;

use crate::model::{
    Actuator, ActuatorKind, Body, Geom, GeomKind, Joint, JointKind, Model, Options,
};
use attrs::Attrs;
use glam::{DMat3, DQuat, DVec3};
use inertia::MassProps;
use orient::{read_orientation, z_to_quat, AngleSettings};
use std::collections::HashSet;
use std::path::Path;
use xml::Element;

/// Loads an MJCF file; `include` paths are relative to the including file.
pub fn load_file(path: impl AsRef<Path>) -> Result<Model, MjcfError> {
    let path = path.as_ref();
    let text = xml::read_bounded(path, xml::MAX_FILE_BYTES).map_err(|e| MjcfError {
        file: path.display().to_string(),
        line: 0,
        element: "mujoco".into(),
        attribute: None,
        message: format!("cannot read model file: {e}"),
    })?;
    load_str(&text, &path.display().to_string(), path.parent())
}

/// Loads MJCF text named `file` in messages; `include` paths are relative to `dir`.
pub fn load_str(text: &str, file: &str, dir: Option<&Path>) -> Result<Model, MjcfError> {
    let root = xml::parse_document(text, file, dir)?;
    Loader::default().load(&root)
}

/// Elements that do not affect dynamics: skipped with a warning.
const SKIPPED_TOP: &[&str] = &[
    "asset",
    "visual",
    "statistic",
    "sensor",
    "tendon",
    "keyframe",
    "size",
    "custom",
    "extension",
];
const SKIPPED_IN_BODY: &[&str] = &["site", "camera", "light"];

const ORIENT: &[&str] = &["quat", "axisangle", "euler", "xyaxes", "zaxis"];
const JOINT_ATTRS: &[&str] = &[
    "name",
    "class",
    "type",
    "pos",
    "axis",
    "range",
    "limited",
    "stiffness",
    "springref",
    "damping",
    "armature",
    "frictionloss",
    "ref",
    "group",
    "margin",
    "solreflimit",
    "solimplimit",
    "solreffriction",
    "solimpfriction",
    "actuatorfrcrange",
    "actuatorfrclimited",
    "user",
];
const GEOM_ATTRS: &[&str] = &[
    "name",
    "class",
    "type",
    "size",
    "fromto",
    "pos",
    "quat",
    "axisangle",
    "euler",
    "xyaxes",
    "zaxis",
    "density",
    "mass",
    "friction",
    "contype",
    "conaffinity",
    "condim",
    "group",
    "rgba",
    "material",
    "solref",
    "solimp",
    "solmix",
    "margin",
    "gap",
    "priority",
    "user",
];
const ACTUATOR_COMMON: &[&str] = &[
    "name",
    "class",
    "joint",
    "gear",
    "ctrlrange",
    "ctrllimited",
    "forcerange",
    "forcelimited",
    "group",
    "user",
];
const POSITION_EXTRA: &[&str] = &["kp", "kv", "inheritrange"];

#[derive(Clone, Copy, PartialEq, Eq)]
enum InertiaFromGeom {
    Auto,
    Always,
    Never,
}

struct Compiler {
    angles: AngleSettings,
    inertia_from_geom: InertiaFromGeom,
    autolimits: bool,
    total_mass: Option<f64>,
}

impl Default for Compiler {
    fn default() -> Self {
        Self {
            angles: AngleSettings::default(),
            inertia_from_geom: InertiaFromGeom::Auto,
            autolimits: true,
            total_mass: None,
        }
    }
}

/// One default class: its parent and the attribute sets it defines per element tag.
struct DefaultClass {
    name: String,
    parent: Option<usize>,
    tags: Vec<(String, Vec<(String, String)>)>,
}

#[derive(Default)]
struct Loader {
    compiler: Compiler,
    classes: Vec<DefaultClass>,
    opt: Options,
    bodies: Vec<Body>,
    joints: Vec<Joint>,
    geoms: Vec<Geom>,
    actuators: Vec<Actuator>,
    excludes: Vec<(usize, usize)>,
    qpos0: Vec<f64>,
    qpos_spring: Vec<f64>,
    dof_parent: Vec<Option<usize>>,
    dof_body: Vec<usize>,
    dof_joint: Vec<usize>,
    dof_armature: Vec<f64>,
    dof_damping: Vec<f64>,
    warned: HashSet<String>,
}

impl Loader {
    fn load(mut self, root: &Element) -> Result<Model, MjcfError> {
        if root.name != "mujoco" {
            return Err(root.error(None, "the top element must be <mujoco>"));
        }
        root.check_attrs(&["model"])?;
        // Settings first, whatever their position in the file.
        for child in &root.children {
            match child.name.as_str() {
                "compiler" => self.read_compiler(child)?,
                "option" => self.read_option(child)?,
                "default" => self.read_defaults(child, None)?,
                _ => {}
            }
        }
        if self.classes.is_empty() {
            self.classes.push(DefaultClass {
                name: "main".into(),
                parent: None,
                tags: Vec::new(),
            });
        }
        self.bodies.push(Body {
            name: "world".into(),
            parent: 0,
            pos: DVec3::ZERO,
            quat: DQuat::IDENTITY,
            mass: 0.0,
            com: DVec3::ZERO,
            inertia: DMat3::ZERO,
            joint_adr: 0,
            joint_num: 0,
            motion_dof: None,
        });
        for child in &root.children {
            match child.name.as_str() {
                "compiler" | "option" | "default" => {}
                "worldbody" => self.read_worldbody(child)?,
                "actuator" | "contact" => {}
                name if SKIPPED_TOP.contains(&name) => self.warn_skip(child),
                "equality" => {
                    return Err(child.error(None, "equality constraints are not supported"))
                }
                other => {
                    return Err(
                        child.error(None, format!("unknown or unsupported element <{other}>"))
                    )
                }
            }
        }
        for child in &root.children {
            match child.name.as_str() {
                "actuator" => self.read_actuators(child)?,
                "contact" => self.read_contact(child)?,
                _ => {}
            }
        }
        if let Some(target) = self.compiler.total_mass {
            let total: f64 = self.bodies.iter().map(|b| b.mass).sum();
            if total <= 0.0 {
                return Err(root.error(
                    None,
                    "compiler settotalmass given but the model has no mass",
                ));
            }
            let s = target / total;
            for b in &mut self.bodies {
                b.mass *= s;
                b.inertia *= s;
            }
        }
        let nv = self.dof_parent.len();
        let mut model = Model {
            name: root.attr("model").unwrap_or("MuJoCo Model").to_string(),
            opt: self.opt,
            bodies: self.bodies,
            joints: self.joints,
            geoms: self.geoms,
            actuators: self.actuators,
            contact_excludes: self.excludes,
            nq: self.qpos0.len(),
            nv,
            qpos0: self.qpos0,
            qpos_spring: self.qpos_spring,
            dof_parent: self.dof_parent,
            dof_body: self.dof_body,
            dof_joint: self.dof_joint,
            dof_armature: self.dof_armature,
            dof_damping: self.dof_damping,
            collision_pairs: Vec::new(),
            geom_rbound: Vec::new(),
            geom_local_mat: Vec::new(),
            dof_ancestors: Vec::new(),
            dof_ancestor_start: Vec::new(),
            dof_chain_runs: Vec::new(),
            dof_chain_run_start: Vec::new(),
        };
        model.finalize_dofs();
        model.finalize_collisions();
        Ok(model)
    }

    fn warn_skip(&mut self, e: &Element) {
        if self.warned.insert(e.name.clone()) {
            log::warn!(
                "{}:{}: <{}> does not affect dynamics here and is skipped",
                e.file,
                e.line,
                e.name
            );
        }
    }

    fn read_compiler(&mut self, e: &Element) -> Result<(), MjcfError> {
        e.check_attrs(&[
            "angle",
            "eulerseq",
            "inertiafromgeom",
            "autolimits",
            "settotalmass",
            "meshdir",
            "texturedir",
            "assetdir",
            "strippath",
            "discardvisual",
            "convexhull",
            "usethread",
            "coordinate",
            "boundmass",
            "boundinertia",
            "balanceinertia",
            "fusestatic",
            "alignfree",
            "inertiagrouprange",
            "fitaabb",
            "saveinertial",
        ])?;
        let a = Attrs::resolve(e, &[]);
        self.compiler.angles.scale = match a.keyword("angle", &["degree", "radian"], "degree")? {
            "radian" => 1.0,
            _ => std::f64::consts::PI / 180.0,
        };
        if let Some(seq) = a.str("eulerseq") {
            let bytes = seq.as_bytes();
            if bytes.len() != 3 || !bytes.iter().all(|c| b"xyzXYZ".contains(c)) {
                return Err(a.error(
                    "eulerseq",
                    format!("'{seq}' is not three of x, y, z, X, Y, Z"),
                ));
            }
            self.compiler.angles.eulerseq = [bytes[0], bytes[1], bytes[2]];
        }
        self.compiler.inertia_from_geom =
            match a.keyword("inertiafromgeom", &["auto", "true", "false"], "auto")? {
                "true" => InertiaFromGeom::Always,
                "false" => InertiaFromGeom::Never,
                _ => InertiaFromGeom::Auto,
            };
        self.compiler.autolimits = a.bool("autolimits")?.unwrap_or(true);
        if let Some(m) = a.f64("settotalmass")? {
            if m > 0.0 {
                self.compiler.total_mass = Some(m);
            }
        }
        if a.keyword("coordinate", &["local", "global"], "local")? == "global" {
            return Err(a.error(
                "coordinate",
                "global coordinates are not supported (MuJoCo removed them too)",
            ));
        }
        for key in ["boundmass", "boundinertia"] {
            if a.f64_or(key, 0.0)? != 0.0 {
                return Err(a.error(key, "non-zero bounds on mass or inertia are not supported"));
            }
        }
        for key in ["fusestatic", "alignfree", "balanceinertia"] {
            if a.bool(key)? == Some(true) {
                return Err(a.error(key, "this compiler option is not supported"));
            }
        }
        Ok(())
    }

    fn read_option(&mut self, e: &Element) -> Result<(), MjcfError> {
        e.check_attrs(&[
            "timestep",
            "gravity",
            "integrator",
            "iterations",
            "tolerance",
            "solver",
            "cone",
            "impratio",
            "jacobian",
            "noslip_iterations",
            "noslip_tolerance",
            "ls_iterations",
            "ls_tolerance",
            "ccd_iterations",
            "ccd_tolerance",
            "sdf_iterations",
            "sdf_initpoints",
            "wind",
            "magnetic",
            "density",
            "viscosity",
            "o_margin",
            "o_solref",
            "o_solimp",
            "o_friction",
            "actuatorgroupdisable",
            "apirate",
        ])?;
        let a = Attrs::resolve(e, &[]);
        if let Some(dt) = a.f64("timestep")? {
            if dt <= 0.0 {
                return Err(a.error("timestep", format!("must be positive, got {dt}")));
            }
            self.opt.timestep = dt;
        }
        if let Some(g) = a.array::<3>("gravity")? {
            self.opt.gravity = DVec3::from_array(g);
        }
        for key in ["density", "viscosity"] {
            if a.f64_or(key, 0.0)? != 0.0 {
                return Err(a.error(key, "fluid forces are not supported"));
            }
        }
        for child in &e.children {
            if child.name != "flag" {
                return Err(child.error(
                    None,
                    format!("unknown element <{}> in <option>", child.name),
                ));
            }
        }
        Ok(())
    }

    fn read_defaults(&mut self, e: &Element, parent: Option<usize>) -> Result<(), MjcfError> {
        let name = match (e.attr("class"), parent) {
            (Some(c), _) => c.to_string(),
            (None, None) => "main".to_string(),
            (None, Some(_)) => {
                return Err(e.error(Some("class"), "a nested <default> needs a class name"))
            }
        };
        e.check_attrs(&["class"])?;
        if self.classes.iter().any(|c| c.name == name) {
            return Err(e.error(
                Some("class"),
                format!("default class '{name}' defined twice"),
            ));
        }
        let idx = self.classes.len();
        self.classes.push(DefaultClass {
            name,
            parent,
            tags: Vec::new(),
        });
        for child in &e.children {
            match child.name.as_str() {
                "default" => self.read_defaults(child, Some(idx))?,
                "joint" => {
                    child.check_attrs(JOINT_ATTRS)?;
                    self.add_default(idx, child);
                }
                "geom" => {
                    child.check_attrs(GEOM_ATTRS)?;
                    self.add_default(idx, child);
                }
                "motor" | "general" => {
                    child.check_attrs(ACTUATOR_COMMON)?;
                    self.add_default(idx, child);
                }
                "position" => {
                    let allowed: Vec<&str> = ACTUATOR_COMMON
                        .iter()
                        .chain(POSITION_EXTRA)
                        .copied()
                        .collect();
                    child.check_attrs(&allowed)?;
                    self.add_default(idx, child);
                }
                "site" | "camera" | "light" | "material" | "mesh" | "tendon" | "pair"
                | "equality" | "velocity" | "intvelocity" | "damper" | "cylinder" | "muscle"
                | "adhesion" | "texture" => {
                    // Defaults of elements we skip or reject where they are used.
                }
                other => {
                    return Err(child.error(None, format!("unknown element <{other}> in <default>")))
                }
            }
        }
        Ok(())
    }

    fn add_default(&mut self, class: usize, e: &Element) {
        let tags = &mut self.classes[class].tags;
        match tags.iter_mut().find(|(t, _)| *t == e.name) {
            Some((_, attrs)) => attrs.extend(e.attrs.iter().cloned()),
            None => tags.push((e.name.clone(), e.attrs.clone())),
        }
    }

    /// The class named `name`, given in attribute `attribute` (`class` or `childclass`) of `e`.
    fn class_index(&self, e: &Element, attribute: &str, name: &str) -> Result<usize, MjcfError> {
        self.classes
            .iter()
            .position(|c| c.name == name)
            .ok_or_else(|| e.error(Some(attribute), format!("unknown default class '{name}'")))
    }

    /// Attribute layers of `tags` along the class chain, outermost first.
    fn default_layers(&self, class: usize, tags: &[&str]) -> Vec<&[(String, String)]> {
        let mut chain = vec![class];
        while let Some(p) = self.classes[*chain.last().unwrap()].parent {
            chain.push(p);
        }
        let mut layers = Vec::new();
        for &c in chain.iter().rev() {
            for tag in tags {
                if let Some((_, attrs)) = self.classes[c].tags.iter().find(|(t, _)| t == tag) {
                    layers.push(attrs.as_slice());
                }
            }
        }
        layers
    }

    fn resolve<'e>(
        &self,
        e: &'e Element,
        tags: &[&str],
        childclass: usize,
    ) -> Result<Attrs<'e>, MjcfError> {
        let class = match e.attr("class") {
            Some(name) => self.class_index(e, "class", name)?,
            None => childclass,
        };
        Ok(Attrs::resolve(e, &self.default_layers(class, tags)))
    }

    fn read_worldbody(&mut self, e: &Element) -> Result<(), MjcfError> {
        e.check_attrs(&[])?;
        for child in &e.children {
            match child.name.as_str() {
                "body" => self.read_body(child, 0, 0)?,
                "geom" => self.read_geom(child, 0, 0)?.map_or((), |_| ()),
                name if SKIPPED_IN_BODY.contains(&name) => self.warn_skip(child),
                "joint" | "freejoint" | "inertial" => {
                    return Err(child.error(
                        None,
                        format!("<{}> is not allowed in <worldbody>", child.name),
                    ))
                }
                other => {
                    return Err(child.error(
                        None,
                        format!("unknown or unsupported element <{other}> in <worldbody>"),
                    ))
                }
            }
        }
        Ok(())
    }

    fn read_body(
        &mut self,
        e: &Element,
        parent: usize,
        childclass: usize,
    ) -> Result<(), MjcfError> {
        let mut allowed = vec!["name", "childclass", "pos", "mocap", "gravcomp", "user"];
        allowed.extend_from_slice(ORIENT);
        e.check_attrs(&allowed)?;
        let childclass = match e.attr("childclass") {
            Some(name) => self.class_index(e, "childclass", name)?,
            None => childclass,
        };
        let a = Attrs::resolve(e, &[]);
        if a.bool("mocap")? == Some(true) {
            return Err(a.error("mocap", "mocap bodies are not supported"));
        }
        if a.f64_or("gravcomp", 0.0)? != 0.0 {
            return Err(a.error("gravcomp", "gravity compensation is not supported"));
        }
        // `bodies` holds the world too.
        Self::within(e, "bodies", self.bodies.len(), MAX_BODIES)?;
        let pos = DVec3::from_array(a.array::<3>("pos")?.unwrap_or([0.0; 3]));
        let quat = read_orientation(&a, &self.compiler.angles)?;
        let id = self.bodies.len();
        let name = e
            .attr("name")
            .map(str::to_string)
            .unwrap_or_else(|| format!("body{id}"));
        let parent_motion = self.bodies[parent].motion_dof;
        self.bodies.push(Body {
            name,
            parent,
            pos,
            quat,
            mass: 0.0,
            com: DVec3::ZERO,
            inertia: DMat3::ZERO,
            joint_adr: self.joints.len(),
            joint_num: 0,
            motion_dof: parent_motion,
        });

        let mut geom_parts = Vec::new();
        let mut inertial: Option<MassProps> = None;
        for child in &e.children {
            match child.name.as_str() {
                "joint" => self.read_joint(child, id, childclass)?,
                "freejoint" => self.read_freejoint(child, id)?,
                "geom" => {
                    if let Some(part) = self.read_geom(child, id, childclass)? {
                        geom_parts.push(part);
                    }
                }
                "inertial" => {
                    if inertial.is_some() {
                        return Err(child.error(None, "a body can have only one <inertial>"));
                    }
                    inertial = Some(self.read_inertial(child)?);
                }
                "body" => {}
                name if SKIPPED_IN_BODY.contains(&name) => self.warn_skip(child),
                other => {
                    return Err(child.error(
                        None,
                        format!("unknown or unsupported element <{other}> in <body>"),
                    ))
                }
            }
        }
        let props = match (self.compiler.inertia_from_geom, inertial) {
            (InertiaFromGeom::Always, _) | (InertiaFromGeom::Auto, None) => {
                MassProps::combine(&geom_parts)
            }
            (_, Some(p)) => p,
            (InertiaFromGeom::Never, None) => MassProps::ZERO,
        };
        let body = &mut self.bodies[id];
        body.mass = props.mass;
        body.com = props.com;
        body.inertia = props.inertia;

        for child in &e.children {
            if child.name == "body" {
                self.read_body(child, id, childclass)?;
            }
        }
        Ok(())
    }

    /// Appends the dofs of a new joint of `body`, chained after the body's current motion dof.
    fn push_joint(
        &mut self,
        joint: Joint,
        damping: f64,
        armature: f64,
        qpos0: &[f64],
        qpos_spring: &[f64],
    ) {
        let jid = self.joints.len();
        let body = joint.body;
        let mut parent = self.bodies[body].motion_dof;
        for _ in 0..joint.kind.nv() {
            let d = self.dof_parent.len();
            self.dof_parent.push(parent);
            self.dof_body.push(body);
            self.dof_joint.push(jid);
            self.dof_armature.push(armature);
            self.dof_damping.push(damping);
            parent = Some(d);
        }
        self.bodies[body].motion_dof = parent;
        self.bodies[body].joint_num += 1;
        self.qpos0.extend_from_slice(qpos0);
        self.qpos_spring.extend_from_slice(qpos_spring);
        self.joints.push(joint);
    }

    /// Fails at `e` when `count` (the count of `what` with `e`'s) is over `max`.
    fn within(e: &Element, what: &str, count: usize, max: usize) -> Result<(), MjcfError> {
        if count > max {
            return Err(e.error(
                None,
                format!("the model has more than {max} {what}, the loader's limit"),
            ));
        }
        Ok(())
    }

    /// Fails at `e` when a joint of `nv` dofs would exceed [`MAX_JOINTS`] or [`MAX_DOFS`].
    fn room_for_joint(&self, e: &Element, nv: usize) -> Result<(), MjcfError> {
        Self::within(e, "joints", self.joints.len() + 1, MAX_JOINTS)?;
        Self::within(
            e,
            "degrees of freedom",
            self.dof_parent.len() + nv,
            MAX_DOFS,
        )
    }

    fn read_freejoint(&mut self, e: &Element, body: usize) -> Result<(), MjcfError> {
        e.check_attrs(&["name", "group", "align"])?;
        self.room_for_joint(e, 6)?;
        if self.bodies[body].parent != 0 {
            return Err(e.error(
                None,
                "a free joint is allowed only in a body whose parent is the world",
            ));
        }
        if self.bodies[body].joint_num > 0 {
            return Err(e.error(None, "a free joint must be the only joint of its body"));
        }
        self.add_free_joint(body, e.attr("name"))
    }

    fn add_free_joint(&mut self, body: usize, name: Option<&str>) -> Result<(), MjcfError> {
        let b = &self.bodies[body];
        let q = [
            b.pos.x, b.pos.y, b.pos.z, b.quat.w, b.quat.x, b.quat.y, b.quat.z,
        ];
        let joint = Joint {
            name: name
                .map(str::to_string)
                .unwrap_or_else(|| format!("joint{}", self.joints.len())),
            kind: JointKind::Free,
            body,
            qpos_adr: self.qpos0.len(),
            dof_adr: self.dof_parent.len(),
            pos: DVec3::ZERO,
            axis: DVec3::Z,
            limited: false,
            range: [0.0, 0.0],
            stiffness: 0.0,
            frictionloss: 0.0,
            actuator_force_range: None,
        };
        self.push_joint(joint, 0.0, 0.0, &q, &q);
        Ok(())
    }

    fn read_joint(&mut self, e: &Element, body: usize, childclass: usize) -> Result<(), MjcfError> {
        e.check_attrs(JOINT_ATTRS)?;
        let a = self.resolve(e, &["joint"], childclass)?;
        let kind = match a.keyword("type", &["free", "ball", "slide", "hinge"], "hinge")? {
            "free" => JointKind::Free,
            "ball" => JointKind::Ball,
            "slide" => JointKind::Slide,
            _ => JointKind::Hinge,
        };
        self.room_for_joint(e, kind.nv())?;
        // A free joint must be alone in its body, whichever comes first (MuJoCo: "free joint can
        // only appear by itself"); the joints of `body` are the last ones read.
        let body_joints = &self.joints[self.bodies[body].joint_adr..];
        if body_joints.iter().any(|j| j.kind == JointKind::Free) {
            return Err(e.error(None, "a free joint must be the only joint of its body"));
        }
        if kind == JointKind::Free {
            if self.bodies[body].parent != 0 || self.bodies[body].joint_num > 0 {
                return Err(a.error(
                    "type",
                    "a free joint must be the only joint of a body whose parent is the world",
                ));
            }
            // MuJoCo gives a free joint the class's damping, armature and stiffness; we accept only zero.
            for key in ["stiffness", "damping", "armature", "frictionloss"] {
                if a.f64_or(key, 0.0)? != 0.0 {
                    return Err(a.error(
                        key,
                        "springs, damping, armature and friction on a free joint are not supported",
                    ));
                }
            }
            return self.add_free_joint(body, e.attr("name"));
        }
        let angular = matches!(kind, JointKind::Hinge | JointKind::Ball);
        let angle_scale = if angular {
            self.compiler.angles.scale
        } else {
            1.0
        };
        let pos = DVec3::from_array(a.array::<3>("pos")?.unwrap_or([0.0; 3]));
        let axis = DVec3::from_array(a.array::<3>("axis")?.unwrap_or([0.0, 0.0, 1.0]));
        let axis_len = axis.length();
        if axis_len < 1e-12 {
            return Err(a.error("axis", "joint axis has zero length"));
        }
        let axis = axis / axis_len;
        let limited = a.limited("limited", "range", self.compiler.autolimits)?;
        let range = a.array::<2>("range")?.unwrap_or([0.0, 0.0]);
        let range = [range[0] * angle_scale, range[1] * angle_scale];
        if limited {
            let ok = match kind {
                // MuJoCo: "range[0] should be 0 in ball joint"; range[1] is the largest angle.
                JointKind::Ball => range[0] == 0.0 && range[1] > 0.0,
                _ => range[0] < range[1],
            };
            if !ok {
                return Err(a.error(
                    "range",
                    format!(
                        "invalid range [{}, {}] for a limited joint",
                        range[0], range[1]
                    ),
                ));
            }
        }
        let stiffness = a.f64_or("stiffness", 0.0)?;
        let damping = a.f64_or("damping", 0.0)?;
        let armature = a.f64_or("armature", 0.0)?;
        let frictionloss = a.f64_or("frictionloss", 0.0)?;
        for (key, v) in [
            ("stiffness", stiffness),
            ("damping", damping),
            ("armature", armature),
            ("frictionloss", frictionloss),
        ] {
            if v < 0.0 {
                return Err(a.error(key, format!("must be non-negative, got {v}")));
            }
        }
        let frc_limited = a.limited(
            "actuatorfrclimited",
            "actuatorfrcrange",
            self.compiler.autolimits,
        )?;
        let actuator_force_range = if frc_limited {
            let r = a.array::<2>("actuatorfrcrange")?.unwrap_or([0.0, 0.0]);
            if r[0] > r[1] {
                return Err(a.error("actuatorfrcrange", "lower bound above upper bound"));
            }
            Some(r)
        } else {
            None
        };
        let (qpos0, qpos_spring): (Vec<f64>, Vec<f64>) = match kind {
            JointKind::Ball => (vec![1.0, 0.0, 0.0, 0.0], vec![1.0, 0.0, 0.0, 0.0]),
            _ => {
                let r = a.f64_or("ref", 0.0)? * angle_scale;
                let s = a.f64_or("springref", 0.0)? * angle_scale;
                (vec![r], vec![s])
            }
        };
        let joint = Joint {
            name: e
                .attr("name")
                .map(str::to_string)
                .unwrap_or_else(|| format!("joint{}", self.joints.len())),
            kind,
            body,
            qpos_adr: self.qpos0.len(),
            dof_adr: self.dof_parent.len(),
            pos,
            axis,
            limited,
            range,
            stiffness,
            frictionloss,
            actuator_force_range,
        };
        self.push_joint(joint, damping, armature, &qpos0, &qpos_spring);
        Ok(())
    }

    /// Reads a geom; returns its mass properties in the body frame (None for planes).
    fn read_geom(
        &mut self,
        e: &Element,
        body: usize,
        childclass: usize,
    ) -> Result<Option<MassProps>, MjcfError> {
        e.check_attrs(GEOM_ATTRS)?;
        Self::within(e, "geoms", self.geoms.len() + 1, MAX_GEOMS)?;
        let a = self.resolve(e, &["geom"], childclass)?;
        let kind = match a.keyword(
            "type",
            &[
                "plane",
                "sphere",
                "capsule",
                "cylinder",
                "ellipsoid",
                "box",
                "mesh",
                "hfield",
                "sdf",
            ],
            "sphere",
        )? {
            "plane" => GeomKind::Plane,
            "sphere" => GeomKind::Sphere,
            "capsule" => GeomKind::Capsule,
            "cylinder" => GeomKind::Cylinder,
            "ellipsoid" => GeomKind::Ellipsoid,
            "box" => GeomKind::Box,
            other => return Err(a.error("type", format!("geom type '{other}' is not supported"))),
        };
        let size_given = a.numbers("size")?.unwrap_or_default();
        if size_given.len() > 3 {
            return Err(a.error(
                "size",
                format!("expected at most 3 numbers, found {}", size_given.len()),
            ));
        }
        let mut size = [0.0; 3];
        size[..size_given.len()].copy_from_slice(&size_given);
        let mut pos = DVec3::from_array(a.array::<3>("pos")?.unwrap_or([0.0; 3]));
        let mut quat = read_orientation(&a, &self.compiler.angles)?;
        if let Some(ft) = a.array::<6>("fromto")? {
            let from = DVec3::new(ft[0], ft[1], ft[2]);
            let to = DVec3::new(ft[3], ft[4], ft[5]);
            let d = to - from;
            let len = d.length();
            if len < 1e-12 {
                return Err(a.error("fromto", "the two end points coincide"));
            }
            match kind {
                GeomKind::Capsule | GeomKind::Cylinder => size[1] = 0.5 * len,
                GeomKind::Box | GeomKind::Ellipsoid => size[2] = 0.5 * len,
                _ => {
                    return Err(a.error(
                        "fromto",
                        "fromto applies to capsule, cylinder, box and ellipsoid only",
                    ))
                }
            }
            pos = 0.5 * (from + to);
            quat = z_to_quat(d / len);
        }
        let needed = match kind {
            GeomKind::Plane => 0,
            GeomKind::Sphere => 1,
            GeomKind::Capsule | GeomKind::Cylinder => 2,
            GeomKind::Ellipsoid | GeomKind::Box => 3,
        };
        if size[..needed].iter().any(|s| *s <= 0.0) {
            return Err(a.error(
                "size",
                format!("this geom type needs {needed} positive size values, got {size:?}"),
            ));
        }
        let friction = a.array_prefix::<3>("friction", [1.0, 0.005, 0.0001])?;
        let condim = a.uint_or("condim", 3)?;
        if ![1, 3, 4, 6].contains(&condim) {
            return Err(a.error("condim", format!("must be 1, 3, 4 or 6, got {condim}")));
        }
        let size = DVec3::from_array(size);
        let geom_id = self.geoms.len();
        self.geoms.push(Geom {
            name: e
                .attr("name")
                .map(str::to_string)
                .unwrap_or_else(|| format!("geom{geom_id}")),
            kind,
            body,
            pos,
            quat,
            size,
            friction,
            contype: a.uint_or("contype", 1)?,
            conaffinity: a.uint_or("conaffinity", 1)?,
            condim,
        });
        if kind == GeomKind::Plane {
            return Ok(None);
        }
        let vol = volume(kind, size);
        let mass = match a.f64("mass")? {
            Some(m) if m < 0.0 => {
                return Err(a.error("mass", format!("must be non-negative, got {m}")))
            }
            Some(m) => m,
            None => {
                let density = a.f64_or("density", 1000.0)?;
                if density < 0.0 {
                    return Err(a.error("density", format!("must be non-negative, got {density}")));
                }
                density * vol
            }
        };
        Ok(Some(MassProps::from_principal(
            mass,
            pos,
            quat,
            principal_inertia(kind, size, mass),
        )))
    }

    fn read_inertial(&mut self, e: &Element) -> Result<MassProps, MjcfError> {
        let mut allowed = vec!["pos", "mass", "diaginertia", "fullinertia"];
        allowed.extend_from_slice(ORIENT);
        e.check_attrs(&allowed)?;
        let a = Attrs::resolve(e, &[]);
        let pos = DVec3::from_array(
            a.array::<3>("pos")?
                .ok_or_else(|| a.error("pos", "missing required attribute"))?,
        );
        let mass = a
            .f64("mass")?
            .ok_or_else(|| a.error("mass", "missing required attribute"))?;
        if mass < 0.0 {
            return Err(a.error("mass", format!("must be non-negative, got {mass}")));
        }
        match (a.array::<3>("diaginertia")?, a.array::<6>("fullinertia")?) {
            (Some(d), None) => {
                if d.iter().any(|v| *v < 0.0) {
                    return Err(a.error("diaginertia", "moments of inertia must be non-negative"));
                }
                let quat = read_orientation(&a, &self.compiler.angles)?;
                Ok(MassProps::from_principal(
                    mass,
                    pos,
                    quat,
                    DVec3::from_array(d),
                ))
            }
            (None, Some(f)) => {
                if ORIENT.iter().any(|k| e.attr(k).is_some()) {
                    return Err(a.error(
                        "fullinertia",
                        "fullinertia cannot be combined with an orientation",
                    ));
                }
                // Order: ixx iyy izz ixy ixz iyz.
                let m = DMat3::from_cols(
                    DVec3::new(f[0], f[3], f[4]),
                    DVec3::new(f[3], f[1], f[5]),
                    DVec3::new(f[4], f[5], f[2]),
                );
                if m.determinant() < 0.0 || f[0] < 0.0 || f[1] < 0.0 || f[2] < 0.0 {
                    return Err(a.error(
                        "fullinertia",
                        "inertia matrix is not positive semi-definite",
                    ));
                }
                Ok(MassProps {
                    mass,
                    com: pos,
                    inertia: m,
                })
            }
            (Some(_), Some(_)) => Err(a.error(
                "fullinertia",
                "give either diaginertia or fullinertia, not both",
            )),
            (None, None) => Err(a.error(
                "diaginertia",
                "missing required attribute (diaginertia or fullinertia)",
            )),
        }
    }

    fn read_actuators(&mut self, e: &Element) -> Result<(), MjcfError> {
        e.check_attrs(&[])?;
        for child in &e.children {
            Self::within(child, "actuators", self.actuators.len() + 1, MAX_ACTUATORS)?;
            let tag = child.name.as_str();
            let allowed: Vec<&str> = match tag {
                "motor" => ACTUATOR_COMMON.to_vec(),
                "position" => ACTUATOR_COMMON
                    .iter()
                    .chain(POSITION_EXTRA)
                    .copied()
                    .collect(),
                other => {
                    return Err(child.error(
                        None,
                        format!("actuator type <{other}> is not supported (use motor or position)"),
                    ))
                }
            };
            child.check_attrs(&allowed)?;
            let a = self.resolve(child, &["general", tag], 0)?;
            let jname = a.str("joint").ok_or_else(|| {
                a.error(
                    "joint",
                    "missing required attribute (only joint transmissions are supported)",
                )
            })?;
            let joint = self
                .joints
                .iter()
                .position(|j| j.name == jname)
                .ok_or_else(|| a.error("joint", format!("no joint named '{jname}'")))?;
            if !matches!(self.joints[joint].kind, JointKind::Hinge | JointKind::Slide) {
                return Err(a.error(
                    "joint",
                    "actuators on ball or free joints are not supported",
                ));
            }
            let gear = a.array_prefix::<6>("gear", [1.0, 0.0, 0.0, 0.0, 0.0, 0.0])?[0];
            let kind = match tag {
                "position" => ActuatorKind::Position {
                    kp: a.f64_or("kp", 1.0)?,
                    kv: a.f64_or("kv", 0.0)?,
                },
                _ => ActuatorKind::Motor,
            };
            let mut ctrl_range =
                if a.limited("ctrllimited", "ctrlrange", self.compiler.autolimits)? {
                    let r = a.array::<2>("ctrlrange")?.unwrap_or([0.0, 0.0]);
                    if r[0] >= r[1] {
                        return Err(
                            a.error("ctrlrange", format!("invalid range [{}, {}]", r[0], r[1]))
                        );
                    }
                    Some(r)
                } else {
                    None
                };
            if tag == "position" {
                let inherit = a.f64_or("inheritrange", 0.0)?;
                if inherit > 0.0 {
                    let j = &self.joints[joint];
                    if !j.limited {
                        return Err(a.error("inheritrange", "the joint has no range to inherit"));
                    }
                    let mid = 0.5 * (j.range[0] + j.range[1]);
                    let half = 0.5 * (j.range[1] - j.range[0]) * inherit;
                    ctrl_range = Some([mid - half, mid + half]);
                }
            }
            let force_range =
                if a.limited("forcelimited", "forcerange", self.compiler.autolimits)? {
                    let r = a.array::<2>("forcerange")?.unwrap_or([0.0, 0.0]);
                    if r[0] > r[1] {
                        return Err(
                            a.error("forcerange", format!("invalid range [{}, {}]", r[0], r[1]))
                        );
                    }
                    Some(r)
                } else {
                    None
                };
            let id = self.actuators.len();
            self.actuators.push(Actuator {
                name: child
                    .attr("name")
                    .map(str::to_string)
                    .unwrap_or_else(|| format!("actuator{id}")),
                kind,
                joint,
                gear,
                ctrl_range,
                force_range,
            });
        }
        Ok(())
    }

    fn read_contact(&mut self, e: &Element) -> Result<(), MjcfError> {
        e.check_attrs(&[])?;
        for child in &e.children {
            match child.name.as_str() {
                "exclude" => {
                    child.check_attrs(&["name", "body1", "body2"])?;
                    let a = Attrs::resolve(child, &[]);
                    let mut ids = [0usize; 2];
                    for (k, key) in ["body1", "body2"].iter().enumerate() {
                        let name = a
                            .str(key)
                            .ok_or_else(|| a.error(key, "missing required attribute"))?;
                        ids[k] = self
                            .bodies
                            .iter()
                            .position(|b| b.name == name)
                            .ok_or_else(|| a.error(key, format!("no body named '{name}'")))?;
                    }
                    self.excludes.push((ids[0].min(ids[1]), ids[0].max(ids[1])));
                }
                "pair" => self.warn_skip(child),
                other => {
                    return Err(child.error(None, format!("unknown element <{other}> in <contact>")))
                }
            }
        }
        Ok(())
    }
}
