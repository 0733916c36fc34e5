"""The one geometry module (see docs/conventions.md): equirect and perspective mapping, rotations, poses,
ray intersection."""
from .equirect import (
    bearing_to_lonlat,
    bearing_to_pixel,
    lonlat_to_bearing,
    pixel_grid_bearings,
    pixel_to_bearing,
    rotate_equirect,
    row_solid_angles,
    sample_equirect,
)
from .perspective import bearing_to_perspective, perspective_grid_bearings, perspective_to_bearing, view_rotation
from .rotations import (
    angular_distance,
    chord_error,
    matrix_to_quat,
    quat_canonical,
    quat_multiply,
    quat_to_matrix,
    rotation_angle,
    rotation_from_rotvec,
    rotation_to_rotvec,
    slerp,
    tangential_error,
)
from .poses import Trajectory, read_tum, write_tum
from .alignment import umeyama
from .transforms import decompose_matrix, safe_quaternions, trs_matrix
from .triangulation import triangulate_point, triangulate_rays

__all__ = [name for name in dir() if not name.startswith("_")]
