// Shadow maps of the key lights in one depth atlas (engine/render/shadows.py): a tile per light, or
// for a lamp among its casters a cube of six faces (+x −x +y −y +z −z), picked by the direction from it.
// A receiver is looked up at its position pushed along its normal by a couple of texels (no acne),
// filtered with a Poisson disc of hardware 2×2 PCF taps whose radius is at least the receiver's
// own pixel footprint (soft edges that do not alias, the same pattern every frame: no shimmer).
uniform sampler2DShadow shadow_atlas;
uniform mat4 shadow_matrix[MAX_LIGHTS * 6];  // world → the light's (face's) clip space, six per light
uniform vec4 shadow_tile[MAX_LIGHTS * 6];    // atlas offset (xy) and scale (zw) of each tile
uniform float shadow_span[MAX_LIGHTS];       // world size of a tile's width (a lamp's: at unit distance)
uniform float shadow_texel[MAX_LIGHTS];      // one texel in tile units (1 / tile size)

const int SHADOW_TAPS = 12;
const vec2 POISSON[SHADOW_TAPS] = vec2[](
    vec2(-0.326, -0.406), vec2(-0.840, -0.074), vec2(-0.696, 0.457), vec2(-0.203, 0.621),
    vec2(0.962, -0.195), vec2(0.473, -0.480), vec2(0.519, 0.767), vec2(0.185, -0.893),
    vec2(0.507, 0.064), vec2(0.896, 0.412), vec2(-0.322, -0.933), vec2(-0.792, -0.598));

// 1 where light i reaches p (normal n), 0 in its shadow; footprint: the receiver's pixel size (world).
// kind: light i's (render_lights), a literal, so only its own path is compiled.
float shadow_visibility(int i, int kind, vec3 p, vec3 n, float footprint) {
    if (LIGHT_SHADOW(kind) == 0) return 1.0;
    float span = shadow_span[i];
    float texel = shadow_texel[i];
    int s = 6 * i;
    if (LIGHT_IS_LAMP(kind)) {
        vec3 d = p - light_where[i].xyz;
        span *= length(d);
        if (LIGHT_SHADOW(kind) == 2) {                                     // the cube face d points into
            vec3 a = abs(d);
            s += (a.x >= a.y && a.x >= a.z) ? (d.x > 0.0 ? 0 : 1) : (a.y >= a.z ? (d.y > 0.0 ? 2 : 3)
                                                                               : (d.z > 0.0 ? 4 : 5));
            span *= max(a.x, max(a.y, a.z)) / length(d);             // a face spans its depth along its axis
        }
    }
    vec4 clip = shadow_matrix[s] * vec4(p + n * (2.0 * texel * span), 1.0);
    if (clip.w <= 0.0) return 1.0;                                   // behind a lamp
    vec3 local = 0.5 * clip.xyz / clip.w + 0.5;
    if (any(lessThan(local.xy, vec2(0.0))) || any(greaterThan(local.xy, vec2(1.0))) || local.z <= 0.0)
        return 1.0;                                                  // outside the casters' frustum
    float ref = min(local.z, 1.0);                                   // beyond the far plane: behind every caster
    float radius = max(1.5 * texel, 0.5 * footprint / span);
    vec4 tile = shadow_tile[s];
    float lit = 0.0;
    for (int k = 0; k < SHADOW_TAPS; ++k) {
        vec2 st = clamp(local.xy + radius * POISSON[k], vec2(0.5 * texel), vec2(1.0 - 0.5 * texel));
        lit += texture(shadow_atlas, vec3(tile.xy + tile.zw * st, ref));
    }
    return lit / float(SHADOW_TAPS);
}
