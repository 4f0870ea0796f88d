//! One module per subcommand: argument struct and the call into the library.
pub mod calibrate;
pub mod eval;
pub mod fuse;
pub mod run;
pub mod simulate;
