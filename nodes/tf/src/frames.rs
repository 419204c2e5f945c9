//! Joint states to TF: the pose of every frame of the URDF ([`crate::urdf`]) from a
//! `sensor_msgs/JointState`, computed from the model's own forward kinematics
//! ([`CartPendulum::joint_points`], [`RotaryPendulum::points`]), one transform per URDF
//! joint (parent link → child link), as `robot_state_publisher` would publish them.

use pendulum_model::{CartPendulum, RotaryPendulum};
use pendulum_msgs::{Header, JointState, Quaternion, TransformStamped, Vector3};

use crate::urdf::link_frame;

/// Why a joint state gives no transforms.
#[derive(Debug, thiserror::Error)]
pub enum TfError {
    /// A joint of the plant is not in the message (or has no position).
    #[error("joint state has no position for joint {0:?}")]
    MissingJoint(String),
    /// A position is NaN or infinite.
    #[error("joint {0:?} position is not finite")]
    NotFinite(String),
    /// The model refused the state.
    #[error("model: {0}")]
    Model(String),
}

/// The plant whose frames are published.
#[derive(Debug, Clone)]
pub enum Plant {
    /// Cart pendulum: joints `cart`, `theta1..N`.
    Cart(CartPendulum),
    /// Rotary pendulum: joints `arm`, `pendulum`.
    Rotary(RotaryPendulum),
}

/// A rotation by `angle` [rad] about the unit axis `axis`.
fn quat(axis: [f64; 3], angle: f64) -> Quaternion {
    let (s, c) = (0.5 * angle).sin_cos();
    Quaternion {
        x: axis[0] * s,
        y: axis[1] * s,
        z: axis[2] * s,
        w: c,
    }
}

fn v3(p: [f64; 3]) -> Vector3 {
    Vector3 {
        x: p[0],
        y: p[1],
        z: p[2],
    }
}

impl Plant {
    /// The root frame of the URDF (not prefixed: both trees hang from it).
    pub fn root(&self) -> &'static str {
        match self {
            Plant::Cart(_) => "rail",
            Plant::Rotary(_) => "base",
        }
    }

    /// The joint names, in the order of the model's coordinates.
    pub fn joint_names(&self) -> Vec<String> {
        match self {
            Plant::Cart(m) => std::iter::once("cart".to_string())
                .chain((1..=m.n_links()).map(|i| format!("theta{i}")))
                .collect(),
            Plant::Rotary(_) => vec!["arm".into(), "pendulum".into()],
        }
    }

    /// The positions of [`Self::joint_names`] in `js` [m, rad].
    fn positions(&self, js: &JointState) -> Result<Vec<f64>, TfError> {
        self.joint_names()
            .into_iter()
            .map(|n| {
                let i = js.name.iter().position(|x| *x == n);
                match i.and_then(|i| js.position.get(i)) {
                    None => Err(TfError::MissingJoint(n)),
                    Some(p) if !p.is_finite() => Err(TfError::NotFinite(n)),
                    Some(&p) => Ok(p),
                }
            })
            .collect()
    }

    /// The model's points at joint positions `q` (in [`Self::joint_names`] order) [m], in
    /// the root frame, named by the URDF frame whose origin they are (`cart`, `link1..N`;
    /// `arm`, `pendulum`), and `tip`: the top of the last link (its `length` along the
    /// frame's z). For checking a URDF's forward kinematics against the model.
    pub fn points(&self, q: &[f64]) -> Result<Vec<(String, [f64; 3])>, TfError> {
        let n = self.joint_names().len();
        if q.len() != n {
            return Err(TfError::Model(format!(
                "{} positions given, the plant has {n} joints",
                q.len()
            )));
        }
        Ok(match self {
            Plant::Cart(m) => {
                let pts = m
                    .joint_points(q[0], &q[1..])
                    .map_err(|e| TfError::Model(e.to_string()))?;
                let p3 = |p: [f64; 2]| [p[0], 0.0, p[1]];
                let mut out = vec![("cart".to_string(), p3(pts[0]))];
                out.extend((0..m.n_links()).map(|i| (link_frame(i), p3(pts[i]))));
                out.push(("tip".into(), p3(pts[m.n_links()])));
                out
            }
            Plant::Rotary(m) => {
                let [pivot, end] = m.points(q[0], q[1]);
                vec![
                    ("arm".into(), [0.0; 3]),
                    ("pendulum".into(), pivot),
                    ("tip".into(), end),
                ]
            }
        })
    }

    /// One transform per URDF joint at the state of `js`, stamped with its stamp; every
    /// frame but the root named `prefix` + its URDF link name (`""` for the estimate,
    /// `"true/"` for the simulator's true state).
    pub fn transforms(
        &self,
        js: &JointState,
        prefix: &str,
    ) -> Result<Vec<TransformStamped>, TfError> {
        let q = self.positions(js)?;
        let root = self.root();
        let name = |f: &str| {
            if f == root {
                f.to_string()
            } else {
                format!("{prefix}{f}")
            }
        };
        let edge = |parent: &str, child: &str, t: [f64; 3], r: Quaternion| TransformStamped {
            header: Header {
                stamp: js.header.stamp,
                frame_id: name(parent),
            },
            child_frame_id: name(child),
            transform: pendulum_msgs::Transform {
                translation: v3(t),
                rotation: r,
            },
        };
        let mut out = Vec::new();
        match self {
            Plant::Cart(m) => {
                let pts = m
                    .joint_points(q[0], &q[1..])
                    .map_err(|e| TfError::Model(e.to_string()))?;
                // The cart frame: at the pivot of link 1, not rotated.
                out.push(edge(
                    "rail",
                    "cart",
                    [pts[0][0], 0.0, pts[0][1]],
                    quat([0.0, 1.0, 0.0], 0.0),
                ));
                // Link i: on its pivot, z along the link (the segment to the next point),
                // relative to its parent (the cart, or link i−1).
                let mut parent = ("cart".to_string(), 0.0_f64);
                for i in 0..m.n_links() {
                    let (a, b) = (pts[i], pts[i + 1]);
                    let phi = (b[0] - a[0]).atan2(b[1] - a[1]);
                    let prev = pts[i.saturating_sub(1)];
                    let (dx, dz) = if i == 0 {
                        (0.0, 0.0)
                    } else {
                        (a[0] - prev[0], a[1] - prev[1])
                    };
                    // The offset in the parent's frame: rotated by −φ_parent about y.
                    let (s, c) = parent.1.sin_cos();
                    let t = [dx * c - dz * s, 0.0, dx * s + dz * c];
                    let child = link_frame(i);
                    out.push(edge(
                        &parent.0,
                        &child,
                        t,
                        quat([0.0, 1.0, 0.0], phi - parent.1),
                    ));
                    parent = (child, phi);
                }
            }
            Plant::Rotary(m) => {
                let [pivot, end] = m.points(q[0], q[1]);
                let psi = pivot[1].atan2(pivot[0]);
                out.push(edge("base", "arm", [0.0; 3], quat([0.0, 0.0, 1.0], psi)));
                // Into the arm frame: rotated by −ψ about z.
                let (s, c) = psi.sin_cos();
                let in_arm = |p: [f64; 3]| [p[0] * c + p[1] * s, -p[0] * s + p[1] * c, p[2]];
                let o = in_arm(pivot);
                let d = in_arm([end[0] - pivot[0], end[1] - pivot[1], end[2] - pivot[2]]);
                let alpha = d[1].atan2(d[2]);
                out.push(edge("arm", "pendulum", o, quat([-1.0, 0.0, 0.0], alpha)));
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pendulum_model::rig::builtin;
    use pendulum_model::{Rig, RotaryRig};

    /// Composes the transforms from the root: each frame's origin and rotation matrix.
    fn compose(tfs: &[TransformStamped]) -> Vec<(String, [f64; 3], [[f64; 3]; 3])> {
        fn rot(q: &Quaternion) -> [[f64; 3]; 3] {
            let (x, y, z, w) = (q.x, q.y, q.z, q.w);
            [
                [
                    1.0 - 2.0 * (y * y + z * z),
                    2.0 * (x * y - z * w),
                    2.0 * (x * z + y * w),
                ],
                [
                    2.0 * (x * y + z * w),
                    1.0 - 2.0 * (x * x + z * z),
                    2.0 * (y * z - x * w),
                ],
                [
                    2.0 * (x * z - y * w),
                    2.0 * (y * z + x * w),
                    1.0 - 2.0 * (x * x + y * y),
                ],
            ]
        }
        let mut frames: Vec<(String, [f64; 3], [[f64; 3]; 3])> = Vec::new();
        let id = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        for t in tfs {
            let (p, r) = frames
                .iter()
                .find(|f| f.0 == t.header.frame_id)
                .map(|f| (f.1, f.2))
                .unwrap_or(([0.0; 3], id));
            let tr = &t.transform.translation;
            let l = [tr.x, tr.y, tr.z];
            let rl = rot(&t.transform.rotation);
            let mut pos = p;
            let mut rr = [[0.0; 3]; 3];
            for i in 0..3 {
                for j in 0..3 {
                    pos[i] += r[i][j] * l[j];
                    for k in 0..3 {
                        rr[i][j] += r[i][k] * rl[k][j];
                    }
                }
            }
            frames.push((t.child_frame_id.clone(), pos, rr));
        }
        frames
    }

    fn js(names: &[&str], pos: &[f64]) -> JointState {
        JointState {
            name: names.iter().map(|s| s.to_string()).collect(),
            position: pos.to_vec(),
            ..Default::default()
        }
    }

    #[test]
    fn cart_frames_follow_the_link_geometry() {
        let rig = Rig::from_yaml_str(builtin::TRIPLE_TABLE2).unwrap();
        let plant = Plant::Cart(CartPendulum::new(&rig).unwrap());
        let (y, th) = (0.12, [0.3, -1.1, 2.0]);
        let tfs = plant
            .transforms(
                &js(
                    &["cart", "theta1", "theta2", "theta3"],
                    &[y, th[0], th[1], th[2]],
                ),
                "true/",
            )
            .unwrap();
        assert_eq!(tfs[0].header.frame_id, "rail");
        assert_eq!(tfs[1].child_frame_id, "true/link1");
        let f = compose(&tfs);
        // By hand, from the crate doc of pendulum_model: pivots at y + Σ L sin φ, Σ L cos φ;
        // each link frame's z axis along the link.
        let mut phi = 0.0;
        let (mut x, mut z) = (y, 0.0);
        for i in 0..3 {
            phi += th[i];
            let (_, p, r) = &f[i + 1];
            assert!((p[0] - x).abs() < 1e-12 && p[1].abs() < 1e-12 && (p[2] - z).abs() < 1e-12);
            assert!((r[0][2] - phi.sin()).abs() < 1e-12 && (r[2][2] - phi.cos()).abs() < 1e-12);
            x += rig.links[i].length * phi.sin();
            z += rig.links[i].length * phi.cos();
        }
        // Missing or bad joints are errors, not panics.
        assert!(matches!(
            plant.transforms(&js(&["cart"], &[0.0]), ""),
            Err(TfError::MissingJoint(_))
        ));
        let bad = js(
            &["cart", "theta1", "theta2", "theta3"],
            &[0.0, f64::NAN, 0.0, 0.0],
        );
        assert!(matches!(
            plant.transforms(&bad, ""),
            Err(TfError::NotFinite(_))
        ));
    }

    #[test]
    fn rotary_frames_follow_the_arm_and_pendulum() {
        let rig = RotaryRig::qube2();
        let plant = Plant::Rotary(RotaryPendulum::new(&rig).unwrap());
        let (th, al) = (2.5, -0.7);
        let f = compose(
            &plant
                .transforms(&js(&["arm", "pendulum"], &[th, al]), "")
                .unwrap(),
        );
        let (lr, lp) = (rig.arm.length, rig.pendulum.length);
        let (_, p, r) = &f[1];
        assert!((p[0] - lr * th.cos()).abs() < 1e-12 && (p[1] - lr * th.sin()).abs() < 1e-12);
        // The pendulum's z axis: sin α e_t + cos α e_z (rotary module doc).
        let dir = [-al.sin() * th.sin(), al.sin() * th.cos(), al.cos()];
        for k in 0..3 {
            assert!((r[k][2] - dir[k]).abs() < 1e-12, "{k}");
        }
        let _ = lp;
    }
}
