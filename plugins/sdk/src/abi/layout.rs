//! Layout check data: what each type crossing the ABI looks like in the build that made it.
//!
//! For every type the table carries its name, size, alignment and an FNV-1a hash over each
//! field's name, `offset_of!` and size, all computed at compile time by
//! [`type_layout!`](crate::type_layout). Two builds whose structs differ in any field's place, size or name
//! disagree on the hash, and the host refuses the plug-in naming the type.

use crate::abi::types::{CreateInfo, StepContext};
use crate::sample::{ActuatorCommand, JointSensor, SensorSample};

/// FNV-1a offset basis.
pub const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

/// Folds `bytes` into the FNV-1a hash `h`.
pub const fn fnv1a(mut h: u64, bytes: &[u8]) -> u64 {
    let mut i = 0;
    while i < bytes.len() {
        h ^= bytes[i] as u64;
        h = h.wrapping_mul(FNV_PRIME);
        i += 1;
    }
    h
}

/// Folds one field (name, byte offset, size) into the hash `h`.
pub const fn hash_field(h: u64, name: &str, offset: usize, size: usize) -> u64 {
    let h = fnv1a(h, name.as_bytes());
    // A separator so ("ab", 1) and ("a", b…) cannot collide by concatenation.
    let h = fnv1a(h, &[0]);
    let h = fnv1a(h, &(offset as u64).to_le_bytes());
    fnv1a(h, &(size as u64).to_le_bytes())
}

/// Size of the field `get` projects to, without a value of `T` (usable in `const`).
pub const fn field_size<T, F>(_get: fn(&T) -> &F) -> usize {
    std::mem::size_of::<F>()
}

/// Name, size, alignment and field hash of one type as a build compiled it.
#[repr(C)]
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct TypeLayout {
    /// Short type name, NUL-padded.
    pub name: [u8; 32],
    /// `size_of` in bytes.
    pub size: u64,
    /// `align_of` in bytes.
    pub align: u64,
    /// [`hash_field`] folded over every field in declaration order.
    pub fields_hash: u64,
}

impl TypeLayout {
    /// A layout record; use [`type_layout!`](crate::type_layout) rather than calling this.
    pub const fn new(name: &str, size: usize, align: usize, fields_hash: u64) -> Self {
        Self {
            name: super::types::fixed(name),
            size: size as u64,
            align: align as u64,
            fields_hash,
        }
    }

    /// The type name as text.
    pub fn name_str(&self) -> String {
        super::types::cstr_field(&self.name)
    }
}

impl std::fmt::Debug for TypeLayout {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} (size {}, align {}, fields hash {:#018x})",
            self.name_str(),
            self.size,
            self.align,
            self.fields_hash
        )
    }
}

/// The [`TypeLayout`] of a `#[repr(C)]` struct in scope, listing **every** field in
/// declaration order: `type_layout!(JointSensor { motor_angle, load_angle, .. })` (without the
/// dots). A missing field is a compile error, so the hash cannot silently skip one.
#[macro_export]
macro_rules! type_layout {
    ($ty:ident { $($field:ident),* $(,)? }) => {{
        // Never called: an exhaustive pattern makes forgetting a field a compile error.
        #[allow(dead_code)]
        const fn exhaustive(v: $ty) {
            let $ty { $($field: _),* } = v;
        }
        #[allow(unused_mut)]
        let mut h = $crate::abi::layout::FNV_OFFSET;
        $(
            h = $crate::abi::layout::hash_field(
                h,
                stringify!($field),
                ::core::mem::offset_of!($ty, $field),
                $crate::abi::layout::field_size(|v: &$ty| &v.$field),
            );
        )*
        $crate::abi::layout::TypeLayout::new(
            stringify!($ty),
            ::core::mem::size_of::<$ty>(),
            ::core::mem::align_of::<$ty>(),
            h,
        )
    }};
}

/// Layouts of every type that crosses the ABI.
#[repr(C)]
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub struct LayoutFingerprint {
    /// [`SensorSample`].
    pub sensor: TypeLayout,
    /// [`JointSensor`] (inside [`SensorSample`]).
    pub joint: TypeLayout,
    /// [`ActuatorCommand`].
    pub command: TypeLayout,
    /// [`CreateInfo`].
    pub create_info: TypeLayout,
    /// [`StepContext`]. Its entry includes the size, so today a context with appended fields
    /// is refused at load; a later minor that appends some must compare only the fields
    /// listed here (the context's `size` then tells the plug-in what else is there).
    pub step_context: TypeLayout,
}

impl LayoutFingerprint {
    /// The fingerprint of this build.
    pub const CURRENT: Self = Self {
        sensor: type_layout!(SensorSample {
            cycle,
            time,
            joint_count,
            status,
            joints
        }),
        joint: type_layout!(JointSensor {
            motor_angle,
            load_angle,
            motor_torque,
            force
        }),
        command: type_layout!(ActuatorCommand {
            cycle,
            controller_id,
            joint_count,
            status,
            torque_ref,
            diag
        }),
        create_info: type_layout!(CreateInfo {
            period_s,
            joint_count,
            reserved
        }),
        step_context: type_layout!(StepContext {
            size,
            reserved,
            skipped,
            period_s,
            interval_s,
            inputs,
            input_count,
            outputs,
            output_count
        }),
    };

    /// Each entry as `(type name, plug-in's layout, host's layout)`, for the host's check.
    pub fn pairs(&self, host: &Self) -> [(&'static str, TypeLayout, TypeLayout); 5] {
        [
            ("SensorSample", self.sensor, host.sensor),
            ("JointSensor", self.joint, host.joint),
            ("ActuatorCommand", self.command, host.command),
            ("CreateInfo", self.create_info, host.create_info),
            ("StepContext", self.step_context, host.step_context),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[repr(C)]
    struct Pair {
        a: f64,
        b: f64,
    }

    mod swapped {
        #[repr(C)]
        pub struct Pair {
            pub b: f64,
            pub a: f64,
        }
    }

    #[test]
    fn swapping_two_fields_of_one_type_changes_the_hash_only() {
        let ours = type_layout!(Pair { a, b });
        let theirs = {
            use swapped::Pair;
            type_layout!(Pair { b, a })
        };
        assert_eq!((ours.size, ours.align), (theirs.size, theirs.align));
        assert_eq!(ours.name_str(), "Pair");
        assert_eq!(ours.name_str(), theirs.name_str());
        assert_ne!(ours.fields_hash, theirs.fields_hash);
    }

    #[test]
    fn field_hash_folds_name_offset_and_size() {
        let base = hash_field(FNV_OFFSET, "a", 0, 8);
        assert_ne!(base, hash_field(FNV_OFFSET, "b", 0, 8));
        assert_ne!(base, hash_field(FNV_OFFSET, "a", 8, 8));
        assert_ne!(base, hash_field(FNV_OFFSET, "a", 0, 4));
        // FNV-1a of "a" is the published test vector 0xaf63dc4c8601ec8c.
        assert_eq!(fnv1a(FNV_OFFSET, b"a"), 0xaf63_dc4c_8601_ec8c);
    }

    #[test]
    fn current_fingerprint_names_its_types() {
        let c = LayoutFingerprint::CURRENT;
        for (name, p, h) in c.pairs(&c) {
            assert_eq!(p.name_str(), name);
            assert_eq!(p, h);
        }
        assert_eq!(c.joint.size, 32);
    }
}
