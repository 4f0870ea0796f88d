//! One module per subcommand (argument struct and the call into the library), and the argument
//! helpers they share (`flag_values`, `matcher`).
pub mod build_map;
pub mod calibrate;
pub mod degrade_photos;
pub mod demo;
pub mod eval;
pub mod eval_loc;
pub mod flag_values;
pub mod fuse;
pub mod localize;
pub mod map_info;
pub mod matcher;
pub mod pairs;
pub mod run;
pub mod run_live;
pub mod simulate;
