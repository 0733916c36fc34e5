// The shot's key lights: a sun (directional, irradiance at normal incidence) or a lamp (point, radiant
// intensity I: irradiance I / d²). A light whose highlight the probes already hold is drawn diffuse only.
#define MAX_LIGHTS 4
uniform vec4 light_where[MAX_LIGHTS];   // w = 0: xyz towards a sun; w = 1: a lamp's position
uniform vec3 light_power[MAX_LIGHTS];   // sun: irradiance; lamp: radiant intensity

// The frame's lights are compiled in (object_pass.light_defines): N_LIGHTS of them, light i of kind
// LIGHT_KIND_i = 4 × (a lamp) + 8 × (drawn with its highlight) + its shadow map (0 none, 1 a tile,
// 2 a cube). Each light is one call with its kind a literal (FOR_EACH_LIGHT), so a light's branches
// fold away: a CPU rasteriser would run both sides of each (a sun's path and a lamp's, the cube
// face's pick, the shadow lookups of a light that has none) and gather uniforms per pixel.
#define LIGHT_IS_LAMP(kind) (((kind) & 4) != 0)
#define LIGHT_SPECULAR(kind) (((kind) & 8) != 0)
#define LIGHT_SHADOW(kind) ((kind) & 3)
#if !defined(N_LIGHTS)
#define N_LIGHTS 0
#endif
#if N_LIGHTS > 4
#error "at most MAX_LIGHTS (4) key lights"
#endif
// CALL(i, kind) once per light (a statement macro: CALL is defined by the caller)
#if N_LIGHTS == 0
#define FOR_EACH_LIGHT
#elif N_LIGHTS == 1
#define FOR_EACH_LIGHT CALL(0, LIGHT_KIND_0)
#elif N_LIGHTS == 2
#define FOR_EACH_LIGHT CALL(0, LIGHT_KIND_0) CALL(1, LIGHT_KIND_1)
#elif N_LIGHTS == 3
#define FOR_EACH_LIGHT CALL(0, LIGHT_KIND_0) CALL(1, LIGHT_KIND_1) CALL(2, LIGHT_KIND_2)
#else
#define FOR_EACH_LIGHT CALL(0, LIGHT_KIND_0) CALL(1, LIGHT_KIND_1) CALL(2, LIGHT_KIND_2) CALL(3, LIGHT_KIND_3)
#endif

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
vec3 light_towards(int i, int kind, vec3 p, out vec3 e) {
    e = light_power[i];
    if (!LIGHT_IS_LAMP(kind)) {
#ifdef SUN_PATCH
        e *= sunlit(i, p);
#endif
        return light_where[i].xyz;
    }
    vec3 to = light_where[i].xyz - p;
    float d2 = max(dot(to, to), 1e-8);
    e /= d2;
    return to * inversesqrt(d2);
}
