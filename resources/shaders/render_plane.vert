// The local scene: a rectangle of the ground plane y = floor_y around the objects and their shadows.
in vec2 in_corner;            // (0..1, 0..1)
uniform vec4 plane_rect;      // x0, z0, x1, z1 (world)
uniform float floor_y;
uniform mat4 view_proj;

out vec3 v_world;

void main() {
    v_world = vec3(mix(plane_rect.x, plane_rect.z, in_corner.x), floor_y, mix(plane_rect.y, plane_rect.w, in_corner.y));
    gl_Position = view_proj * vec4(v_world, 1.0);
}
