// Overlay triangles (lines, points, handles) in device pixels from the top-left corner.
in vec2 in_px;
in vec4 in_colour;
uniform vec2 viewport;
out vec4 v_colour;

void main() {
    v_colour = in_colour;
    gl_Position = vec4(in_px.x / viewport.x * 2.0 - 1.0, 1.0 - in_px.y / viewport.y * 2.0, 0.0, 1.0);
}
