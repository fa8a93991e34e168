//! Checks a plug-in file before it is mapped: `dlopen` of a truncated or foreign file can
//! kill the whole process with SIGBUS (a segment the kernel maps past the end of the file), so
//! the host refuses anything that is not a complete ELF shared object for this machine.
//!
//! The check runs on the control thread or at start, never on the real-time path. It reads the
//! headers and the loadable part of the file once; parsing uses the `object` crate (gimli-rs)
//! rather than hand-written ELF code.

use object::read::elf::{FileHeader, ProgramHeader, SectionHeader};
use object::{Endianness, ReadRef, elf};
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

/// Why a file cannot be a loadable plug-in.
#[derive(Debug, thiserror::Error)]
pub enum PluginFileError {
    /// The file cannot be read.
    #[error("cannot read plug-in file {path}: {reason}")]
    Read {
        /// File.
        path: PathBuf,
        /// OS error.
        reason: std::io::Error,
    },
    /// Not an ELF shared object of this machine, or incomplete.
    #[error("plug-in file {path} is not a loadable shared object: {reason}")]
    Invalid {
        /// File.
        path: PathBuf,
        /// What is wrong, e.g. "truncated: segment 2 ends at byte 81920 of a 5000-byte file".
        reason: String,
    },
    /// The file changed while it was read (a build still writing it).
    #[error(
        "plug-in file {path} is still being written (its size or modification time changed while it was read); try again when the build has finished"
    )]
    Unstable {
        /// File.
        path: PathBuf,
    },
}

/// The ELF machine of the host, if it is one this check knows.
fn host_machine() -> Option<elf::Machine> {
    match std::env::consts::ARCH {
        "x86_64" => Some(elf::EM_X86_64),
        "aarch64" => Some(elf::EM_AARCH64),
        "riscv64" => Some(elf::EM_RISCV),
        _ => None,
    }
}

/// Checks that `data` is a complete 64-bit little-endian ELF shared object for this machine:
/// the header, every program header and section header, and every segment and section with
/// file contents lie inside the data.
pub fn check_elf(data: &[u8]) -> Result<(), String> {
    check_elf_in(data).map(|_| ())
}

/// The part of a checked file the dynamic loader maps: the headers and every segment's file
/// contents (a plug-in's debug information and symbol table lie outside it: most of a
/// release build's file).
struct LoadablePart {
    len: u64,
    /// The copy may drop the section header table (nothing the loader needs refers to it).
    strip_sections: bool,
}

/// [`check_elf`] of `data`, in memory or a file read only where its headers are.
fn check_elf_in<'d, R: ReadRef<'d>>(data: R) -> Result<LoadablePart, String> {
    let len = data
        .len()
        .map_err(|_| "cannot tell its length".to_string())?;
    if len < 4 || data.read_bytes_at(0, 4) != Ok(&b"\x7fELF"[..]) {
        return Err(format!("no ELF magic number ({len} bytes)"));
    }
    let header = elf::FileHeader64::<Endianness>::parse(data).map_err(|e| format!("{e}"))?;
    let endian = header.endian().map_err(|e| format!("{e}"))?;
    let e_type = header.e_type(endian);
    if e_type != elf::ET_DYN {
        return Err(format!("ELF type {e_type}, not a shared object (ET_DYN)"));
    }
    let machine = header.e_machine(endian);
    if let Some(host) = host_machine()
        && machine != host
    {
        return Err(format!(
            "built for ELF machine {machine}, this host is {} ({host})",
            std::env::consts::ARCH
        ));
    }
    let segments = header
        .program_headers(endian, data)
        .map_err(|e| format!("truncated program headers: {e}"))?;
    let table_end = header.e_phoff(endian) + std::mem::size_of_val(segments) as u64;
    let mut loadable = table_end.max(std::mem::size_of_val(header) as u64);
    for (i, p) in segments.iter().enumerate() {
        let end = p.p_offset(endian).checked_add(p.p_filesz(endian));
        match end {
            Some(end) if end <= len => loadable = loadable.max(end),
            _ => {
                return Err(format!(
                    "truncated: segment {i} ends at byte {} of a {len}-byte file",
                    end.map_or("overflow".to_string(), |e| e.to_string())
                ));
            }
        }
    }
    let sections = header
        .section_headers(endian, data)
        .map_err(|e| format!("truncated section headers: {e}"))?;
    for (i, s) in sections.iter().enumerate() {
        if s.sh_type(endian) == elf::SHT_NOBITS {
            continue;
        }
        let end = s.sh_offset(endian).checked_add(s.sh_size(endian));
        if end.is_none_or(|end| end > len) {
            return Err(format!(
                "truncated: section {i} ends at byte {} of a {len}-byte file",
                end.map_or("overflow".to_string(), |e| e.to_string())
            ));
        }
    }
    Ok(LoadablePart {
        len: loadable,
        // A program header count too large for its field is kept in section 0.
        strip_sections: header.e_phnum(endian) < elf::PN_XNUM,
    })
}

/// Makes an image cut after its loadable part a well-formed ELF file without section headers
/// (`e_shoff`, `e_shentsize`, `e_shnum`, `e_shstrndx` zero: the ELF64 header's offsets 40,
/// 58, 60 and 62), so nothing reads a table past its end.
fn drop_section_table(image: &mut [u8]) {
    image[40..48].fill(0);
    image[58..64].fill(0);
}

fn stamp(path: &Path) -> std::io::Result<(u64, SystemTime)> {
    let m = std::fs::metadata(path)?;
    Ok((m.len(), m.modified()?))
}

/// How long a file must have been left alone before it is trusted as finished.
const SETTLE: Duration = Duration::from_millis(200);

/// Checks that `path` is a complete shared object once it is stable, and returns the image to
/// map: the file's loadable part (headers and segments) as read, without its section header
/// table. Only the headers and that part are read: a release plug-in's debug information and
/// symbols, about nine tenths of its file here, are neither read nor copied (they made reading
/// and copying each plug-in most of a scheduler's start-up), so plug-in frames in a backtrace
/// have no names.
///
/// A file modified less than [`SETTLE`] ago is read again after that time and refused if its
/// size or modification time moved meanwhile.
pub fn read_checked(path: &Path) -> Result<Vec<u8>, PluginFileError> {
    let read_err = |reason| PluginFileError::Read {
        path: path.to_path_buf(),
        reason,
    };
    let before = stamp(path).map_err(read_err)?;
    let young = before.1.elapsed().is_ok_and(|age| age < SETTLE) || before.1.elapsed().is_err();
    if young {
        std::thread::sleep(SETTLE);
    }
    let file = std::fs::File::open(path).map_err(read_err)?;
    let part = check_elf_in(&object::ReadCache::new(&file)).map_err(|reason| {
        PluginFileError::Invalid {
            path: path.to_path_buf(),
            reason,
        }
    })?;
    let mut image = vec![0; part.len as usize];
    let read = std::os::unix::fs::FileExt::read_exact_at(&file, &mut image, 0);
    let after = stamp(path).map_err(read_err)?;
    if after != before {
        return Err(PluginFileError::Unstable {
            path: path.to_path_buf(),
        });
    }
    read.map_err(read_err)?;
    if part.strip_sections {
        drop_section_table(&mut image);
    }
    Ok(image)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The running test binary is an ELF file of this machine (a PIE, so `ET_DYN`), which
    /// gives a real, complete image to cut up without building a plug-in.
    fn own_image() -> Vec<u8> {
        std::fs::read(std::env::current_exe().unwrap()).unwrap()
    }

    /// A real shared library this process has mapped (the C library), found in its maps.
    fn mapped_library() -> Vec<u8> {
        let maps = std::fs::read_to_string("/proc/self/maps").unwrap();
        let path = maps
            .lines()
            .filter_map(|l| l.split_whitespace().nth(5))
            .find(|p| p.contains("/libc.so") || p.contains("/libc-"))
            .expect("libc is mapped");
        std::fs::read(path).unwrap()
    }

    #[test]
    fn complete_shared_library_passes() {
        check_elf(&mapped_library()).unwrap();
    }

    #[test]
    fn truncated_image_is_refused_at_every_cut() {
        let data = own_image();
        for cut in [0, 3, 5000, 64 * 1024, data.len() / 2, data.len() - 1] {
            let e = check_elf(&data[..cut]).expect_err(&format!("cut at {cut} passed"));
            assert!(!e.is_empty());
        }
        let e = check_elf(&data[..5000]).unwrap_err();
        assert!(e.contains("truncated"), "{e}");
    }

    #[test]
    fn foreign_files_are_refused_with_the_reason() {
        assert!(check_elf(b"").unwrap_err().contains("no ELF magic"));
        assert!(
            check_elf(b"#!/bin/sh\necho hi\n")
                .unwrap_err()
                .contains("no ELF magic")
        );
        let mut data = own_image();
        // e_machine at offset 18 (little-endian u16): pretend an ARM (40) build.
        data[18] = 40;
        data[19] = 0;
        let e = check_elf(&data).unwrap_err();
        assert!(e.contains("machine"), "{e}");
        let mut data = own_image();
        // e_type at offset 16: a relocatable object (1) is not a shared object.
        data[16] = 1;
        data[17] = 0;
        assert!(check_elf(&data).unwrap_err().contains("ET_DYN"));
    }

    #[test]
    fn read_checked_names_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("libtrunc.so");
        std::fs::write(&p, &own_image()[..5000]).unwrap();
        let e = read_checked(&p).unwrap_err().to_string();
        assert!(e.contains("libtrunc.so") && e.contains("truncated"), "{e}");
        let missing = dir.path().join("libmissing.so");
        let e = read_checked(&missing).unwrap_err().to_string();
        assert!(e.contains("libmissing.so"), "{e}");
    }

    #[test]
    fn the_image_is_the_loadable_part_without_section_headers() {
        let full = mapped_library();
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("libc-copy.so");
        std::fs::write(&p, &full).unwrap();
        let image = read_checked(&p).unwrap();
        assert!(image.len() <= full.len());
        // Every segment's bytes are there, unchanged; only the section table fields differ.
        assert_eq!(image[..40], full[..40]);
        assert_eq!(image[64..], full[64..image.len()]);
        assert_eq!(&image[40..48], &[0; 8]);
        assert_eq!(&image[60..62], &[0; 2]);
        check_elf(&image).unwrap();
        let header = elf::FileHeader64::<Endianness>::parse(&image[..]).unwrap();
        let endian = header.endian().unwrap();
        let segments = header.program_headers(endian, &image[..]).unwrap();
        let end = (segments.iter())
            .map(|p| p.p_offset(endian) + p.p_filesz(endian))
            .max()
            .unwrap();
        assert!(end <= image.len() as u64 && !segments.is_empty());
        // Cut anywhere inside a segment, the file is refused as before.
        std::fs::write(&p, &full[..end as usize - 1]).unwrap();
        let e = read_checked(&p).unwrap_err().to_string();
        assert!(e.contains("truncated"), "{e}");
    }
}
