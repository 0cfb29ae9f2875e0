//! The library half of the `apprentice` command: its file formats and the atomic
//! writing of its outputs, so that other programs (and the project's property tests)
//! can read and write the same files.
//!
//! The command itself is `src/main.rs`; the file formats are specified in
//! `docs/formats.md`.

pub mod format;
pub mod memory;
pub mod output;
