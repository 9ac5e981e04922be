//! Persistence and interchange of isoterra worlds, apart from the render data so that the render
//! crates build without SQLite: world files ([`worldfile`]: SQLite, the edited chunks compressed
//! and checksummed, atomic saves, writer locks), import ([`import`]: PNG heightmaps and `.npy`
//! volumes) and mesh export ([`mesh`]: marching cubes to glTF / OBJ).

pub mod import;
pub mod mesh;
pub mod stream_file;
pub mod worldfile;
