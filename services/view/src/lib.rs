//! The live viewer (`bilateral-view`): every topic of a run and a 3D scene of both arms, the
//! paper, the ruler or protractor, the pencil trace and the force at the slave's tip, served
//! to Foxglove over its WebSocket protocol; and the same for a recorded episode
//! (`bilateral view FILE.mcap`). A reader like any other: it never slows a publisher.

pub mod app;
pub mod client;
pub mod feed;
pub mod replay;
pub mod scene;
pub mod service;
