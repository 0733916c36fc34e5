// The viewport's image (the composited frame) as a quad over a rectangle of the viewport, given in
// device pixels from the top-left corner; no vertex buffer (gl_VertexID 0..3, a triangle strip).
uniform vec4 rect;          // x, y, w, h (pixels, top-left origin)
uniform vec2 viewport;      // the framebuffer's size in pixels
out vec2 v_uv;

void main() {
    vec2 corner = vec2(float(gl_VertexID & 1), float((gl_VertexID >> 1) & 1));
    vec2 px = rect.xy + corner * rect.zw;
    v_uv = corner;                                  // v = 0 at the image's top row
    gl_Position = vec4(px.x / viewport.x * 2.0 - 1.0, 1.0 - px.y / viewport.y * 2.0, 0.0, 1.0);
}
