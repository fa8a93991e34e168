//! `copy_table` reads exactly the bytes a plug-in's table declares: a 2.0 table placed to end
//! at a page that cannot be read is copied without touching that page.

use super::{copy_table, no_ports};
use crate::abi::{
    Controller, CreateInfo, PluginVTable, StepContext, VTABLE_SIZE_2_0, Validate, vtable_for,
};
use crate::sample::{ActuatorCommand, SensorSample};
use crate::signals::PortTable;

#[derive(serde::Deserialize)]
struct NoParams {}
impl Validate for NoParams {}

struct Zero(NoParams);
impl Controller for Zero {
    const NAME: &'static str = "zero";
    type Params = NoParams;
    fn new(p: NoParams, _: &CreateInfo) -> Result<Self, String> {
        Ok(Zero(p))
    }
    fn process(
        &mut self,
        _: &StepContext,
        _: &SensorSample,
        _: &mut ActuatorCommand,
    ) -> Result<(), String> {
        Ok(())
    }
    fn params_mut(&mut self) -> &mut NoParams {
        &mut self.0
    }
}

static FULL: PluginVTable = vtable_for::<Zero>("1.2.3", false);

/// The host's stand-in `ports` entry point, as an address.
fn stub() -> usize {
    let f: unsafe extern "C" fn(*mut PortTable) = no_ports;
    f as usize
}

/// Two anonymous pages, the second unreadable; unmapped on drop.
struct Guarded {
    base: *mut u8,
    page: usize,
}

impl Guarded {
    fn new() -> Self {
        // SAFETY: sysconf takes a constant.
        let page = unsafe { libc::sysconf(libc::_SC_PAGESIZE) } as usize;
        // SAFETY: a fresh private anonymous mapping; nothing else refers to it.
        let base = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                2 * page,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_PRIVATE | libc::MAP_ANONYMOUS,
                -1,
                0,
            )
        };
        assert_ne!(base, libc::MAP_FAILED);
        let base = base.cast::<u8>();
        // SAFETY: the second page is inside the mapping just made.
        let r = unsafe { libc::mprotect(base.add(page).cast(), page, libc::PROT_NONE) };
        assert_eq!(r, 0);
        Guarded { base, page }
    }

    /// The first `n` bytes of `FULL`, placed to end where the unreadable page begins.
    fn table_ending_at_guard(&self, n: usize) -> *const PluginVTable {
        // SAFETY: `n` < one page, so the destination lies in the readable first page; the
        // source is a whole table of at least `n` bytes.
        unsafe {
            let dst = self.base.add(self.page - n);
            std::ptr::copy_nonoverlapping((&raw const FULL).cast::<u8>(), dst, n);
            dst.cast()
        }
    }
}

impl Drop for Guarded {
    fn drop(&mut self) {
        // SAFETY: the mapping made in `new`, unused after this.
        unsafe { libc::munmap(self.base.cast(), 2 * self.page) };
    }
}

#[test]
fn a_2_0_table_is_copied_without_reading_past_its_end() {
    let g = Guarded::new();
    let t = g.table_ending_at_guard(VTABLE_SIZE_2_0);
    // SAFETY: `VTABLE_SIZE_2_0` readable bytes of a table of this layout.
    let copy = unsafe { copy_table(t, VTABLE_SIZE_2_0) };
    assert_eq!(copy.name, FULL.name);
    assert_eq!(copy.step as usize, FULL.step as usize);
    assert_eq!(copy.destroy as usize, FULL.destroy as usize);
    assert_eq!(copy.ports as usize, stub());
}

#[test]
fn a_full_table_keeps_its_own_ports_and_nothing_past_it_is_read() {
    let g = Guarded::new();
    let full = std::mem::size_of::<PluginVTable>();
    let t = g.table_ending_at_guard(full);
    // A newer minor's larger size: still only the host's table is read.
    // SAFETY: `full` readable bytes; `full + 64` declared, of which only `full` are read.
    let copy = unsafe { copy_table(t, full + 64) };
    assert_eq!(copy.ports as usize, FULL.ports as usize);
    assert_ne!(copy.ports as usize, stub());
}
