// The shot's key lights as punctual lights: a sun (directional, irradiance at normal incidence) or a
// lamp (point, radiant intensity I: irradiance I / d²). A light whose highlight the probes already
// hold is drawn diffuse only.
#define MAX_LIGHTS 4
uniform int n_lights;
uniform vec4 light_where[MAX_LIGHTS];   // w = 0: xyz towards a sun; w = 1: a lamp's position
uniform vec3 light_power[MAX_LIGHTS];   // sun: irradiance; lamp: radiant intensity
uniform int light_specular[MAX_LIGHTS];

vec3 punctual_lights(vec3 p, vec3 n, vec3 v, float n_v, float alpha, vec3 diffuse_colour, vec3 f0) {
    vec3 total = vec3(0.0);
    for (int i = 0; i < n_lights; ++i) {
        vec3 l = light_where[i].xyz;
        vec3 e = light_power[i];
        if (light_where[i].w > 0.5) {
            vec3 to = light_where[i].xyz - p;
            float d2 = max(dot(to, to), 1e-8);
            l = to * inversesqrt(d2);
            e /= d2;
        }
        float n_l = dot(n, l);
        if (n_l <= 0.0) continue;
        vec3 h = normalize(l + v);
        vec3 f = fresnel_schlick(f0, clamp(dot(v, h), 0.0, 1.0));
        vec3 brdf = (1.0 - f) * diffuse_colour / PI;
        if (light_specular[i] != 0)
            brdf += f * ggx_distribution(clamp(dot(n, h), 0.0, 1.0), alpha) * smith_visibility(n_v, n_l, alpha);
        total += brdf * e * n_l;
    }
    return total;
}
