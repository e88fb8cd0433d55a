"""Ground-truth rendering: pinhole cameras (OpenCV convention) and a ray tracer with cast shadows."""

from splatrl.render.camera import camera_center, camera_rays, fibonacci_sphere, look_at, pixel_rays
from splatrl.render.raytrace import GroundTruthRenderer

__all__ = ["GroundTruthRenderer", "look_at", "camera_center", "pixel_rays", "camera_rays", "fibonacci_sphere"]
