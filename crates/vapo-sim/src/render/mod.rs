//! Cameras and the software rasterizer.
