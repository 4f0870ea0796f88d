//! Synthetic scenarios with exact ground truth: a described world (walls, posters, doors, trees,
//! vehicles, AprilTags, moving occluders, lighting), a pedestrian walking a route through it with a
//! phone, the phone's IMU, and ray-cast camera images of a mapping capture and of the walk.
//!
//! Frames: the world frame is right-handed, z up, metres. Poses are named `world_from_phone`,
//! `world_from_cam`; the camera frame is OpenCV/COLMAP's (x right, y down, z forward).

pub mod config;
mod curves;
pub mod gait;
pub mod holding;
pub mod imu_model;
pub mod walk;
mod walk_path;

pub mod build;
pub mod camera;
pub mod colmap_export;
pub mod mapping;
pub mod output;
pub mod render;
mod rounding;
pub mod scenario;
pub mod scene;
pub mod seeds;
pub mod tags;
pub mod texture;
pub mod world;
