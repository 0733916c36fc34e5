// Shadow maps of the key lights, one tile per light in one depth atlas (engine/render/shadows.py).
// A receiver is looked up at its position pushed along its normal by a couple of texels (no acne),
// filtered with a Poisson disc of hardware 2×2 PCF taps whose radius is at least the receiver's
// own pixel footprint (soft edges that do not alias, the same pattern every frame: no shimmer).
uniform sampler2DShadow shadow_atlas;
uniform int shadow_on[MAX_LIGHTS];
uniform mat4 shadow_matrix[MAX_LIGHTS];   // world → the light's clip space
uniform vec4 shadow_tile[MAX_LIGHTS];     // atlas offset (xy) and scale (zw) of the light's tile
uniform float shadow_span[MAX_LIGHTS];    // world size of the tile's width (a lamp's: at unit distance)
uniform float shadow_texel;               // one texel in tile units (1 / tile size)

const int SHADOW_TAPS = 12;
const vec2 POISSON[SHADOW_TAPS] = vec2[](
    vec2(-0.326, -0.406), vec2(-0.840, -0.074), vec2(-0.696, 0.457), vec2(-0.203, 0.621),
    vec2(0.962, -0.195), vec2(0.473, -0.480), vec2(0.519, 0.767), vec2(0.185, -0.893),
    vec2(0.507, 0.064), vec2(0.896, 0.412), vec2(-0.322, -0.933), vec2(-0.792, -0.598));

// 1 where light i reaches p (normal n), 0 in its shadow; footprint: the receiver's pixel size (world).
// NO_SHADOWS (no light has a map this frame) compiles the lookups out.
float shadow_visibility(int i, vec3 p, vec3 n, float footprint) {
#ifdef NO_SHADOWS
    return 1.0;
#else
    if (shadow_on[i] == 0) return 1.0;
    float span = shadow_span[i];
    if (light_where[i].w > 0.5) span *= length(light_where[i].xyz - p);
    vec4 clip = shadow_matrix[i] * vec4(p + n * (2.0 * shadow_texel * span), 1.0);
    if (clip.w <= 0.0) return 1.0;                                   // behind a lamp
    vec3 local = 0.5 * clip.xyz / clip.w + 0.5;
    if (any(lessThan(local.xy, vec2(0.0))) || any(greaterThan(local.xy, vec2(1.0))) || local.z <= 0.0)
        return 1.0;                                                  // outside the casters' frustum
    float ref = min(local.z, 1.0);                                   // beyond the far plane: behind every caster
    float radius = max(1.5 * shadow_texel, 0.5 * footprint / span);
    float lit = 0.0;
    for (int k = 0; k < SHADOW_TAPS; ++k) {
        vec2 st = clamp(local.xy + radius * POISSON[k], vec2(0.5 * shadow_texel), vec2(1.0 - 0.5 * shadow_texel));
        lit += texture(shadow_atlas, vec3(shadow_tile[i].xy + shadow_tile[i].zw * st, ref));
    }
    return lit / float(SHADOW_TAPS);
#endif
}
