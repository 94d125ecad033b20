//! The arm: physical parameters of links and joints, beam elements and modes, the chain's
//! equations of motion and its rigid inverse dynamics. It knows nothing of integrators.

pub mod beam;
pub mod chain;
pub mod compiled;
pub mod exact;
pub mod lanes;
pub mod modes;
pub mod spin;
pub mod statics;

pub use chain::{Chain, Workspace};
pub use compiled::{CompiledChain, CompiledWorkspace, Nonlinear};

use crate::config::ArmConfig;
pub use crate::config::Kinematics;

/// One link's physical parameters (SI units).
#[derive(Debug, Clone, PartialEq)]
pub struct LinkParams {
    /// m
    pub length: f64,
    /// Young's modulus, N/m^2
    pub e_modulus: f64,
    /// area moment of inertia for bending in the plane of motion, m^4
    pub i_area: f64,
    /// kg/m^3
    pub rho: f64,
    /// cross-section area, m^2
    pub area: f64,
    /// Hermite elements of a flexible link
    pub elements: usize,
    /// modal reduction to this many clamped-free modes (None: full FE)
    pub modes: Option<usize>,
    /// damping ratio of the first clamped-free mode (stiffness-proportional Rayleigh)
    pub zeta: f64,
    /// outer-fibre distance for bending stress, m (None: `sqrt(3 I / A)`, a rectangle)
    pub outer_fibre: Option<f64>,
    /// Pa
    pub yield_strength: Option<f64>,
    /// floating-frame beam (today's) or geometrically exact centreline, when flexible
    pub kinematics: Kinematics,
}

impl LinkParams {
    pub fn mass(&self) -> f64 {
        self.rho * self.area * self.length
    }

    /// Outer-fibre distance: a rectangle `b x h` has `I/A = h^2/12`, so `h/2 = sqrt(3 I / A)`.
    pub fn outer_fibre(&self) -> f64 {
        self.outer_fibre
            .unwrap_or_else(|| (3.0 * self.i_area / self.area).sqrt())
    }
}

/// One joint's parameters.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct JointParams {
    /// joint spring, torque `-kf q`, N m/rad
    pub kf: f64,
    /// viscous joint friction, N m s/rad
    pub friction: f64,
    /// motor point mass carried at the tip of the previous link (ignored for joint 1, on the base), kg
    pub motor_mass: f64,
    /// rotary inertia of that motor's housing, turning with the previous link's tip, kg m^2
    pub motor_inertia: f64,
    /// rotor and gearing reflected to the joint, turning with this link's base frame, kg m^2
    pub hub_inertia: f64,
}

/// The whole arm.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmParams {
    /// m/s^2 along -y
    pub g: f64,
    pub foreshortening: bool,
    /// payload point mass at the last tip, kg
    pub payload_mass: f64,
    /// payload rotary inertia, kg m^2
    pub payload_inertia: f64,
    pub links: Vec<LinkParams>,
    pub joints: Vec<JointParams>,
}

impl ArmParams {
    pub fn from_config(c: &ArmConfig) -> Self {
        let links: Vec<LinkParams> = c
            .links
            .iter()
            .map(|l| LinkParams {
                length: l.length,
                e_modulus: l.e_modulus,
                i_area: l.resolved_i(),
                rho: l.rho,
                area: l.resolved_area(),
                elements: l.elements,
                modes: l.modes,
                zeta: l.zeta,
                outer_fibre: l.resolved_outer_fibre(),
                yield_strength: l.yield_strength,
                kinematics: l.kinematics,
            })
            .collect();
        let joints = c
            .joints
            .iter()
            .map(|j| JointParams {
                kf: j.kf,
                friction: j.friction,
                motor_mass: j.motor_mass,
                motor_inertia: j.motor_inertia,
                hub_inertia: j.hub_inertia,
            })
            .collect();
        let last_mass = links.last().map(LinkParams::mass).unwrap_or(0.0);
        ArmParams {
            g: c.g,
            foreshortening: c.foreshortening,
            payload_mass: c
                .payload_mass
                .unwrap_or_else(|| c.payload_ratio.unwrap_or(0.0) * last_mass),
            payload_inertia: c.payload_inertia,
            links,
            joints,
        }
    }

    /// Point mass and rotary inertia carried at the tip of link `i`: the next joint's motor,
    /// or the payload for the last link.
    pub fn tip_load(&self, i: usize) -> (f64, f64) {
        if i + 1 < self.links.len() {
            let j = &self.joints[i + 1];
            (j.motor_mass, j.motor_inertia)
        } else {
            (self.payload_mass, self.payload_inertia)
        }
    }
}
