// The selection's outline from the id pass's mask (same view, same size as the framebuffer):
// a band where a pixel outside the selection has a selected pixel within `radius`, and a faint
// tint over the selection itself.
uniform isampler2D mask;    // object index + 1 where selected, 0 elsewhere; rows bottom first
uniform int radius;
uniform vec4 line_colour;   // straight alpha
uniform vec4 fill_colour;
out vec4 colour;

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    ivec2 size = textureSize(mask, 0);
    bool inside = texelFetch(mask, clamp(p, ivec2(0), size - 1), 0).r != 0;
    bool near = false;
    for (int dy = -radius; dy <= radius && !near; ++dy) {
        for (int dx = -radius; dx <= radius; ++dx) {
            if (dx * dx + dy * dy > radius * radius) continue;
            ivec2 q = p + ivec2(dx, dy);
            if (any(lessThan(q, ivec2(0))) || any(greaterThanEqual(q, size))) continue;
            if (texelFetch(mask, q, 0).r != 0) { near = true; break; }
        }
    }
    vec4 c = inside ? fill_colour : (near ? line_colour : vec4(0.0));
    if (c.a <= 0.0) discard;
    colour = vec4(c.rgb * c.a, c.a);
}
