// The shot's key lights: a sun (directional, irradiance at normal incidence) or a lamp (point, radiant
// intensity I: irradiance I / d²). A light whose highlight the probes already hold is drawn diffuse only.
#define MAX_LIGHTS 4
uniform int n_lights;
uniform vec4 light_where[MAX_LIGHTS];   // w = 0: xyz towards a sun; w = 1: a lamp's position
uniform vec3 light_power[MAX_LIGHTS];   // sun: irradiance; lamp: radiant intensity
uniform int light_specular[MAX_LIGHTS];

#ifdef SUN_PATCH
// a sun through a window (frame_scene.DirectionalLight.sunlit_outline): it reaches p only if p's ray
// towards it comes from the sunlit patch of floor, a convex polygon given by its edges' half-planes
#define MAX_PATCH_EDGES 12
uniform vec3 patch_edges[MAX_LIGHTS * MAX_PATCH_EDGES];  // (a, b, c): a·x + b·z + c ≥ 0 inside, |(a, b)| = 1
uniform int patch_edge_count[MAX_LIGHTS];                // 0: the light reaches everywhere
uniform float patch_floor_y[MAX_LIGHTS];
uniform float patch_soft[MAX_LIGHTS];                    // the edge's width (world units)

float sunlit(int i, vec3 p) {
    int n = patch_edge_count[i];
    vec3 s = light_where[i].xyz;
    vec2 q = p.xz - s.xz * ((p.y - patch_floor_y[i]) / max(s.y, 1e-3));
    float inside = 1e9;
    for (int k = 0; k < MAX_PATCH_EDGES; ++k) {
        vec3 e = patch_edges[i * MAX_PATCH_EDGES + k];
        inside = k < n ? min(inside, e.x * q.x + e.y * q.y + e.z) : inside;
    }
    return n == 0 ? 1.0 : clamp(inside / max(patch_soft[i], 1e-6) + 0.5, 0.0, 1.0);
}
#endif

// (unit direction towards light i, its irradiance at normal incidence) at p
vec3 light_towards(int i, vec3 p, out vec3 e) {
    e = light_power[i];
#ifdef SUN_PATCH
    if (light_where[i].w < 0.5) e *= sunlit(i, p);
#endif
    if (light_where[i].w < 0.5) return light_where[i].xyz;
    vec3 to = light_where[i].xyz - p;
    float d2 = max(dot(to, to), 1e-8);
    e /= d2;
    return to * inversesqrt(d2);
}
