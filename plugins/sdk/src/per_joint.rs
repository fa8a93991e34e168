//! [`PerJoint`]: a controller parameter given once for every joint or once per joint.
//!
//! In the experiment a scalar (`k_p: 31.2`) applies to every joint and a list
//! (`k_p: [31.2, 25.0, 40.0]`) gives joint j its entry j. The list's length is checked against
//! the bench's joints when the controller is created ([`PerJoint::check_len`]: the error names
//! the parameter), and each value like a scalar ([`PerJoint::each`], naming `k_p[j]`). A
//! scalar's [`PerJoint::get`] is the number itself, so one-joint arithmetic is unchanged. The
//! values sit in a fixed array: `Copy`, nothing allocated, real-time safe to read.
//!
//! ```
//! use backdrive_sdk::per_joint::PerJoint;
//! let k: PerJoint = serde_json::from_str("[1.0, 2.0]").unwrap();
//! assert_eq!((k.get(0), k.get(1)), (1.0, 2.0));
//! assert!(k.check_len("k", 3).unwrap_err().contains("`k`"));
//! let all: PerJoint = serde_json::from_str("5.0").unwrap();
//! assert_eq!(all.get(3), 5.0);
//! ```

use crate::sample::MAX_JOINTS;
use serde::de::{self, SeqAccess, Visitor};
use serde::{Deserialize, Deserializer};

/// One number for every joint, or a list of one per joint (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PerJoint {
    values: [f64; MAX_JOINTS],
    /// Entries of a list; 0 for a scalar.
    len: usize,
}

impl PerJoint {
    /// `v` for every joint.
    pub const fn all(v: f64) -> Self {
        Self {
            values: [v; MAX_JOINTS],
            len: 0,
        }
    }

    /// The value of joint `j` (a list's last entry past its end, which
    /// [`PerJoint::check_len`] refuses at creation).
    #[inline]
    pub fn get(&self, j: usize) -> f64 {
        self.values[j.min(self.len.max(1) - 1).min(MAX_JOINTS - 1)]
    }

    /// A list must give exactly `joints` entries (a scalar fits any count); the error names
    /// parameter `name`.
    pub fn check_len(&self, name: &str, joints: u32) -> Result<(), String> {
        if self.len == 0 || self.len == joints as usize {
            return Ok(());
        }
        let noun = if joints == 1 { "joint" } else { "joints" };
        Err(format!(
            "`{name}` lists {} values but the bench has {joints} {noun} (give one per joint, or \
             one number for all)",
            self.len
        ))
    }

    /// Checks every value with `check` (e.g. [`crate::abi::require_positive`]), naming
    /// `name` for a scalar and `name[j]` for entry j of a list.
    pub fn each(
        &self,
        name: &str,
        check: impl Fn(&str, f64) -> Result<(), String>,
    ) -> Result<(), String> {
        if self.len == 0 {
            return check(name, self.values[0]);
        }
        for (j, v) in self.values[..self.len].iter().enumerate() {
            check(&format!("{name}[{j}]"), *v)?;
        }
        Ok(())
    }
}

/// Table I's J_L for every joint (a serde default).
pub fn table1_j_l_all() -> PerJoint {
    PerJoint::all(crate::table1::J_L)
}

/// Table I's D_L for every joint (a serde default).
pub fn table1_d_l_all() -> PerJoint {
    PerJoint::all(crate::table1::D_L)
}

impl From<f64> for PerJoint {
    fn from(v: f64) -> Self {
        Self::all(v)
    }
}

impl<'de> Deserialize<'de> for PerJoint {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_any(PerJointVisitor)
    }
}

struct PerJointVisitor;

impl<'de> Visitor<'de> for PerJointVisitor {
    type Value = PerJoint;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(
            f,
            "a number or a list of 1 to {MAX_JOINTS} numbers (one per joint)"
        )
    }

    fn visit_f64<E: de::Error>(self, v: f64) -> Result<PerJoint, E> {
        Ok(PerJoint::all(v))
    }

    fn visit_i64<E: de::Error>(self, v: i64) -> Result<PerJoint, E> {
        Ok(PerJoint::all(v as f64))
    }

    fn visit_u64<E: de::Error>(self, v: u64) -> Result<PerJoint, E> {
        Ok(PerJoint::all(v as f64))
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<PerJoint, A::Error> {
        let mut p = PerJoint::all(0.0);
        while let Some(v) = seq.next_element::<f64>()? {
            if p.len == MAX_JOINTS {
                return Err(de::Error::invalid_length(p.len + 1, &self));
            }
            p.values[p.len] = v;
            p.len += 1;
        }
        if p.len == 0 {
            return Err(de::Error::invalid_length(0, &self));
        }
        Ok(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(json: &str) -> Result<PerJoint, String> {
        serde_json::from_str(json).map_err(|e| e.to_string())
    }

    #[test]
    fn a_scalar_applies_to_every_joint_and_fits_any_count() {
        let p = parse("31.2").unwrap();
        assert!((0..MAX_JOINTS).all(|j| p.get(j) == 31.2));
        assert_eq!(parse("3").unwrap().get(2), 3.0);
        for n in 1..=MAX_JOINTS as u32 {
            p.check_len("k_p", n).unwrap();
        }
    }

    #[test]
    fn a_list_gives_one_value_per_joint_and_must_match_the_joints() {
        let p = parse("[1.0, 2.5, 4]").unwrap();
        assert_eq!([p.get(0), p.get(1), p.get(2)], [1.0, 2.5, 4.0]);
        p.check_len("k_d", 3).unwrap();
        let e = p.check_len("k_d", 2).unwrap_err();
        assert!(
            e.contains("`k_d`") && e.contains("3 values") && e.contains("2 joints"),
            "{e}"
        );
        let one = p.check_len("k_d", 1).unwrap_err();
        assert!(one.contains("the bench has 1 joint ("), "{one}");
        assert!(parse("[]").is_err());
        assert!(
            parse("[1, 2, 3, 4, 5]")
                .unwrap_err()
                .contains("list of 1 to 4")
        );
        assert!(parse("\"x\"").unwrap_err().contains("a number or a list"));
    }

    #[test]
    fn each_value_is_checked_under_its_index() {
        let check = |n: &str, v: f64| if v >= 0.0 { Ok(()) } else { Err(n.to_string()) };
        assert_eq!(
            parse("[1, -1]").unwrap().each("b", check),
            Err("b[1]".into())
        );
        assert_eq!(parse("-2").unwrap().each("b", check), Err("b".into()));
        parse("[0, 2]").unwrap().each("b", check).unwrap();
    }
}
