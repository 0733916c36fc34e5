// The key lights as punctual lights on a surface, each through its shadow map (render_lights and
// render_shadow are prepended): one call per light, its kind a literal (render_lights' FOR_EACH_LIGHT).
vec3 punctual_light(int i, int kind, vec3 p, vec3 n, vec3 v, float n_v, float alpha, vec3 diffuse_colour,
                    vec3 f0, float footprint) {
    vec3 e;
    vec3 l = light_towards(i, kind, p, e);
    float n_l = dot(n, l);
    if (n_l <= 0.0) return vec3(0.0);
    vec3 h = normalize(l + v);
    vec3 f = fresnel_schlick(f0, clamp(dot(v, h), 0.0, 1.0));
    vec3 brdf = (1.0 - f) * diffuse_colour / PI;
    if (LIGHT_SPECULAR(kind))
        brdf += f * ggx_distribution(clamp(dot(n, h), 0.0, 1.0), alpha) * smith_visibility(n_v, n_l, alpha);
    return brdf * e * n_l * shadow_visibility(i, kind, p, n, footprint);
}

vec3 punctual_lights(vec3 p, vec3 n, vec3 v, float n_v, float alpha, vec3 diffuse_colour, vec3 f0,
                     float footprint) {
    vec3 total = vec3(0.0);
#define CALL(i, kind) total += punctual_light(i, kind, p, n, v, n_v, alpha, diffuse_colour, f0, footprint);
    FOR_EACH_LIGHT
#undef CALL
    return total;
}
