//! The plant's own rigid-body dynamics: recursive Newton-Euler (RNEA) for the bias forces and
//! the composite-rigid-body algorithm (CRBA) for the mass matrix, over the link inertials, in
//! `{B}` coordinates.
//!
//! This is deliberately a second, independent path from the control crate's
//! Jacobian-transpose gravity model: only the frames ([`ArmPoses`]) are shared. The hot loop
//! works on plain `[f64; 3]` arrays (no allocation, and cheap even in unoptimised test builds).
//!
//! # RNEA (all vectors in `{B}`, `{B}` inertial)
//!
//! Joint `i` turns about the unit axis `z_i` through `o_i`; `o_i` is fixed in both link
//! `i − 1` and link `i` (it lies on the joint axis). Link `i` has mass `m_i`, centre of mass
//! `c_i = o_i + r_i` and inertia `I_i` about `c_i` (rotated into `{B}`: `R_i I R_iᵀ`). The
//! gripper is a point mass `m_H` at `{H}` on the last link. Gravity enters as an upward
//! acceleration `g ẑ` of the base (the classic RNEA trick), so the result is the torque that
//! *produces* the motion against gravity:
//!
//! ```text
//! outward  ω_i = ω_{i−1} + z_i q̇_i
//!          α_i = α_{i−1} + z_i q̈_i + ω_{i−1} × z_i q̇_i
//!          a_i = a_{i−1} + α_{i−1} × d_i + ω_{i−1} × (ω_{i−1} × d_i),   d_i = o_i − o_{i−1}
//!          a_ci = a_i + α_i × r_i + ω_i × (ω_i × r_i)
//!          F_i = m_i a_ci,   N_i = I_i α_i + ω_i × I_i ω_i
//! inward   f_i = F_i + f_{i+1}
//!          n_i = N_i + r_i × F_i + n_{i+1} + (o_{i+1} − o_i) × f_{i+1}
//!          τ_i = z_i · n_i
//! ```
//!
//! (`a_0 = g ẑ`; the gripper's `m_H a_H` joins the last link as a child attached at `{H}`.)
//! With `q̈ = 0` this gives the bias `h(q, q̇) = C(q, q̇) q̇ + g(q)`; with `q̇ = 0`, no gravity
//! and `q̈ = e_j` it gives column `j` of `M(q)` (used by the tests to check the CRBA).
//!
//! # CRBA
//!
//! Walking inward, the composite body `k` (links `k..`, gripper included) gets its mass `m_k^c`,
//! centre of mass `c_k^c` and inertia `I_k^c` about it (parallel-axis theorem). A unit `q̈_k`
//! from rest turns it about `z_k`: it needs the force `F = m_k^c z_k × (c_k^c − o_k)` and the
//! moment `N = I_k^c z_k` about `c_k^c`, and nothing else moves, so for every `i ≤ k`
//! `M_ik = M_ki = z_i · (N + (c_k^c − o_i) × F)`.

use handguide_control::kinematics::{ArmModel, ArmPoses, MAX_DOF};

/// A vector in `{B}`.
pub(crate) type V3 = [f64; 3];
/// A 3 × 3 matrix, row-major.
pub(crate) type M3 = [[f64; 3]; 3];
/// A joint-space vector (first `dof` entries used).
pub(crate) type JointVec = [f64; MAX_DOF];
/// A joint-space matrix (leading `dof × dof` block used).
pub(crate) type JointMat = [[f64; MAX_DOF]; MAX_DOF];

#[inline]
pub(crate) fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

#[inline]
pub(crate) fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[inline]
pub(crate) fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}

#[inline]
pub(crate) fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
pub(crate) fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

#[inline]
fn mat_vec(m: &M3, v: V3) -> V3 {
    [dot(m[0], v), dot(m[1], v), dot(m[2], v)]
}

/// `a + b × (b × c)`-style helper: `ω × (ω × r)`.
#[inline]
fn centripetal(w: V3, r: V3) -> V3 {
    cross(w, cross(w, r))
}

/// The link inertia matrix in its joint frame from `[ixx, iyy, izz, ixy, ixz, iyz]`.
pub(crate) fn inertia_matrix(i: &[f64; 6]) -> M3 {
    let [ixx, iyy, izz, ixy, ixz, iyz] = *i;
    [[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]
}

/// `R A Rᵀ`.
fn rotate_inertia(r: &M3, a: &M3) -> M3 {
    let mut ra = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            ra[i][j] = r[i][0] * a[0][j] + r[i][1] * a[1][j] + r[i][2] * a[2][j];
        }
    }
    let mut out = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            out[i][j] = ra[i][0] * r[j][0] + ra[i][1] * r[j][1] + ra[i][2] * r[j][2];
        }
    }
    out
}

/// Adds the parallel-axis term of a point mass `m` at offset `d` from the reference point:
/// `m (|d|² 1 − d dᵀ)`.
fn add_point_inertia(out: &mut M3, m: f64, d: V3) {
    let dd = dot(d, d);
    for i in 0..3 {
        for j in 0..3 {
            let delta = if i == j { dd } else { 0.0 };
            out[i][j] += m * (delta - d[i] * d[j]);
        }
    }
}

/// Per-configuration geometry and inertia of every link in `{B}`, computed once per
/// evaluation and shared by the bias and mass-matrix passes. Fixed-size (no allocation).
#[derive(Debug, Clone, Copy)]
pub(crate) struct LinkFrames {
    pub(crate) dof: usize,
    /// Joint origins `o_i`.
    pub(crate) origin: [V3; MAX_DOF],
    /// Joint axes `z_i` (unit).
    pub(crate) axis: [V3; MAX_DOF],
    /// `c_i − o_i`.
    pub(crate) com_offset: [V3; MAX_DOF],
    /// Inertia about `c_i`, axes of `{B}`.
    pub(crate) inertia: [M3; MAX_DOF],
    /// Link masses.
    pub(crate) mass: [f64; MAX_DOF],
    /// The hand point `H`.
    pub(crate) hand: V3,
    /// Gripper point mass.
    pub(crate) gripper_mass: f64,
}

impl LinkFrames {
    pub(crate) fn new(model: &ArmModel, poses: &ArmPoses) -> Self {
        let dof = model.dof();
        let mut frames = Self {
            dof,
            origin: [[0.0; 3]; MAX_DOF],
            axis: [[0.0; 3]; MAX_DOF],
            com_offset: [[0.0; 3]; MAX_DOF],
            inertia: [[[0.0; 3]; 3]; MAX_DOF],
            mass: [0.0; MAX_DOF],
            hand: poses.hand_position_m().into(),
            gripper_mass: model.gripper_mass_kg(),
        };
        for (i, (joint, pose)) in model
            .joints()
            .iter()
            .zip(poses.base_from_joint())
            .enumerate()
        {
            let q = pose.rotation.quaternion();
            let (w, x, y, z) = (q.w, q.i, q.j, q.k);
            let r = [
                [
                    1.0 - 2.0 * (y * y + z * z),
                    2.0 * (x * y - w * z),
                    2.0 * (x * z + w * y),
                ],
                [
                    2.0 * (x * y + w * z),
                    1.0 - 2.0 * (x * x + z * z),
                    2.0 * (y * z - w * x),
                ],
                [
                    2.0 * (x * z - w * y),
                    2.0 * (y * z + w * x),
                    1.0 - 2.0 * (x * x + y * y),
                ],
            ];
            frames.origin[i] = pose.translation.vector.into();
            frames.axis[i] = [r[0][2], r[1][2], r[2][2]];
            frames.com_offset[i] = mat_vec(&r, joint.link.com_m);
            frames.inertia[i] = rotate_inertia(&r, &inertia_matrix(&joint.link.inertia_kgm2));
            frames.mass[i] = joint.link.mass_kg;
        }
        frames
    }

    /// Centre of mass of link `i` in `{B}`.
    pub(crate) fn com(&self, i: usize) -> V3 {
        add(self.origin[i], self.com_offset[i])
    }

    /// Inverse dynamics `τ = M(q) q̈ + C(q, q̇) q̇ + g(q)` by RNEA, for a base accelerating
    /// upward at `gravity_mps2` (pass 0 to drop gravity).
    pub(crate) fn inverse_dynamics(
        &self,
        qd: &JointVec,
        qdd: &JointVec,
        gravity_mps2: f64,
    ) -> JointVec {
        let n = self.dof;
        let mut force = [[0.0; 3]; MAX_DOF];
        let mut moment = [[0.0; 3]; MAX_DOF];
        let mut omega = [0.0; 3];
        let mut alpha = [0.0; 3];
        let mut acc = [0.0, 0.0, gravity_mps2];
        let mut hand_force = [0.0; 3];
        for i in 0..n {
            if i > 0 {
                let d = sub(self.origin[i], self.origin[i - 1]);
                acc = add(acc, add(cross(alpha, d), centripetal(omega, d)));
            }
            let spin = scale(self.axis[i], qd[i]);
            alpha = add(alpha, add(scale(self.axis[i], qdd[i]), cross(omega, spin)));
            omega = add(omega, spin);
            let r = self.com_offset[i];
            let acc_com = add(acc, add(cross(alpha, r), centripetal(omega, r)));
            force[i] = scale(acc_com, self.mass[i]);
            let inertia = &self.inertia[i];
            moment[i] = add(
                mat_vec(inertia, alpha),
                cross(omega, mat_vec(inertia, omega)),
            );
            if i == n - 1 {
                let r = sub(self.hand, self.origin[i]);
                let acc_hand = add(acc, add(cross(alpha, r), centripetal(omega, r)));
                hand_force = scale(acc_hand, self.gripper_mass);
            }
        }
        let mut tau = [0.0; MAX_DOF];
        // The gripper acts on the last link at H: a "child" attached there.
        let mut f_child = hand_force;
        let mut n_child = [0.0; 3];
        let mut child_at = self.hand;
        for i in (0..n).rev() {
            let f = add(force[i], f_child);
            let m = add(
                add(moment[i], cross(self.com_offset[i], force[i])),
                add(n_child, cross(sub(child_at, self.origin[i]), f_child)),
            );
            tau[i] = dot(self.axis[i], m);
            f_child = f;
            n_child = m;
            child_at = self.origin[i];
        }
        tau
    }

    /// The bias forces `h(q, q̇) = C(q, q̇) q̇ + g(q)`.
    pub(crate) fn bias(&self, qd: &JointVec, gravity_mps2: f64) -> JointVec {
        self.inverse_dynamics(qd, &[0.0; MAX_DOF], gravity_mps2)
    }

    /// The joint-space mass matrix `M(q)` by the composite-rigid-body algorithm. Rows and
    /// columns past `dof` are zero.
    pub(crate) fn mass_matrix(&self) -> JointMat {
        let mut m = [[0.0; MAX_DOF]; MAX_DOF];
        // The composite body, starting with the gripper point mass.
        let mut c_mass = self.gripper_mass;
        let mut c_com = self.hand;
        let mut c_inertia = [[0.0; 3]; 3];
        for k in (0..self.dof).rev() {
            let (lm, lc) = (self.mass[k], self.com(k));
            let total = c_mass + lm;
            let com = if total > 0.0 {
                scale(add(scale(c_com, c_mass), scale(lc, lm)), 1.0 / total)
            } else {
                lc
            };
            let mut inertia = self.inertia[k];
            for (a, b) in inertia.iter_mut().zip(&c_inertia) {
                for (x, y) in a.iter_mut().zip(b) {
                    *x += y;
                }
            }
            add_point_inertia(&mut inertia, c_mass, sub(c_com, com));
            add_point_inertia(&mut inertia, lm, sub(lc, com));
            c_mass = total;
            c_com = com;
            c_inertia = inertia;

            let z = self.axis[k];
            let f = scale(cross(z, sub(c_com, self.origin[k])), c_mass);
            let nc = mat_vec(&c_inertia, z);
            for i in 0..=k {
                let value = dot(self.axis[i], add(nc, cross(sub(c_com, self.origin[i]), f)));
                m[i][k] = value;
                m[k][i] = value;
            }
        }
        m
    }

    /// The gravity potential `Σ m_i g z(c_i) + m_H g z(H)`.
    pub(crate) fn potential_energy(&self, gravity_mps2: f64) -> f64 {
        let links: f64 = (0..self.dof).map(|i| self.mass[i] * self.com(i)[2]).sum();
        gravity_mps2 * (links + self.gripper_mass * self.hand[2])
    }
}

/// Solves `A x = b` for symmetric positive definite `A` (its leading `n × n` block) by
/// Cholesky, without allocation. `None` when `A` is not positive definite.
pub(crate) fn cholesky_solve(a: &JointMat, b: &JointVec, n: usize) -> Option<JointVec> {
    let mut l = [[0.0; MAX_DOF]; MAX_DOF];
    for i in 0..n {
        for j in 0..=i {
            let mut sum = a[i][j];
            for k in 0..j {
                sum -= l[i][k] * l[j][k];
            }
            if i == j {
                if !(sum > 0.0 && sum.is_finite()) {
                    return None;
                }
                l[i][i] = sum.sqrt();
            } else {
                l[i][j] = sum / l[j][j];
            }
        }
    }
    let mut y = [0.0; MAX_DOF];
    for i in 0..n {
        let mut sum = b[i];
        for k in 0..i {
            sum -= l[i][k] * y[k];
        }
        y[i] = sum / l[i][i];
    }
    let mut x = [0.0; MAX_DOF];
    for i in (0..n).rev() {
        let mut sum = y[i];
        for k in i + 1..n {
            sum -= l[k][i] * x[k];
        }
        x[i] = sum / l[i][i];
    }
    Some(x)
}
