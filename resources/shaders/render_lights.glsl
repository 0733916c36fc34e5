// The shot's key lights: a sun (directional, irradiance at normal incidence) or a lamp (point, radiant
// intensity I: irradiance I / d²). A light whose highlight the probes already hold is drawn diffuse only.
#define MAX_LIGHTS 4
uniform int n_lights;
uniform vec4 light_where[MAX_LIGHTS];   // w = 0: xyz towards a sun; w = 1: a lamp's position
uniform vec3 light_power[MAX_LIGHTS];   // sun: irradiance; lamp: radiant intensity
uniform int light_specular[MAX_LIGHTS];

// (unit direction towards light i, its irradiance at normal incidence) at p
vec3 light_towards(int i, vec3 p, out vec3 e) {
    e = light_power[i];
    if (light_where[i].w < 0.5) return light_where[i].xyz;
    vec3 to = light_where[i].xyz - p;
    float d2 = max(dot(to, to), 1e-8);
    e /= d2;
    return to * inversesqrt(d2);
}
