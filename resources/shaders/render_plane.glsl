// Differential rendering of the ground plane (Debevec 1998; Tarko et al. 2019, eq. 5). The plane's
// diffuse albedo is taken from the video under it, ρ = B / E_without, so L_without = B exactly and
// B + L_with − L_without = B · (1 + (E_with − E_without) / E_without): plane_change is that relative
// change of the plane's irradiance the objects make at a point of the plane, 0 where they change
// nothing. The composite pass evaluates it where each output pixel's ray meets the plane (render_brdf,
// render_ibl, render_lights and render_shadow are prepended).
//   E_without: the probe's SH9 irradiance of an upward normal and the key lights;
//   E_with: each key light through its shadow map, and the SH9 term less the sky each object hides,
//   the object taken as a sphere (its bounds' centre, the geometric mean of its half extents): a sphere
//   of angular radius asin(r/d) at elevation θ hides π (r/d)² sin θ of the cosine-weighted hemisphere,
//   times the probe's radiance L(ω) towards it (faded out between 2 and 4 radii: a contact effect).
#define MAX_OCCLUDERS 8
uniform vec4 plane_rect;                 // x0, z0, x1, z1 (world): the local scene's rectangle
uniform float floor_y;
uniform vec4 occluders[MAX_OCCLUDERS];   // xyz centre, w radius

#ifdef PLANE
vec3 sh_radiance(vec3 d) {
    const float c0 = 0.282094791773878, c1 = 0.488602511902920, c2 = 1.092548430592079;
    const float c3 = 0.315391565252520, c4 = 0.546274215296040;
    return c0 * sh9[0] + c1 * (d.y * sh9[1] + d.z * sh9[2] + d.x * sh9[3])
         + c2 * d.x * d.y * sh9[4] + c2 * d.y * d.z * sh9[5] + c3 * (3.0 * d.z * d.z - 1.0) * sh9[6]
         + c2 * d.x * d.z * sh9[7] + c4 * (d.x * d.x - d.y * d.y) * sh9[8];
}

// Light i (of kind ``kind``, a literal: render_lights' FOR_EACH_LIGHT) adds its irradiance to both,
// and what its shadow takes to the change.
void light_on_plane(int i, int kind, vec3 p, float footprint, inout vec3 without, inout vec3 change) {
    vec3 e;
    vec3 l = light_towards(i, kind, p, e);
    float up = max(l.y, 0.0);
    without += e * up;
    change += (shadow_visibility(i, kind, p, vec3(0.0, 1.0, 0.0), footprint) - 1.0) * e * up;
}

// footprint: the pixel's size on the plane (world), which the shadow filter is no finer than. Compiled
// for the frame's N_OCCLUDERS and lights (constants: a CPU rasteriser runs a loop's body at least
// once whatever its uniform bound) and PLANE_SKY (a probe lights the plane).
vec3 plane_change(vec3 v_world, float footprint) {
    const vec3 n = vec3(0.0, 1.0, 0.0);
    vec3 without = vec3(0.0);
    vec3 change = vec3(0.0);                 // E_with − E_without, exactly 0 where nothing changes
#ifdef PLANE_SKY
    without = sh_irradiance(n);
    vec3 hidden = vec3(0.0);
    for (int k = 0; k < N_OCCLUDERS; ++k) {
        vec3 to = occluders[k].xyz - v_world;
        float d = length(to);
        float r = occluders[k].w;
        float s = min(r / d, 1.0);
        float fade = 1.0 - smoothstep(2.0 * r, 4.0 * r, d);
        vec3 h = PI * s * s * (to.y / d) * fade * max(sh_radiance(to / d), vec3(0.0));
        hidden += (to.y <= 0.0 || d >= 4.0 * r) ? vec3(0.0) : h;
    }
    change -= min(hidden, without);
#endif
#define CALL(i, kind) light_on_plane(i, kind, v_world, footprint, without, change);
    FOR_EACH_LIGHT
#undef CALL
    return max(change / max(without, vec3(1e-8)), vec3(-1.0));
}
#endif
