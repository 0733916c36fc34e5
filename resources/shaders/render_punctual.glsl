// The key lights as punctual lights on a surface, each through its shadow map (render_lights and
// render_shadow are prepended); N_LIGHTS: the frame's count, a constant (a loop runs at least once on a
// CPU rasteriser whatever its uniform bound).
vec3 punctual_lights(vec3 p, vec3 n, vec3 v, float n_v, float alpha, vec3 diffuse_colour, vec3 f0,
                     float footprint) {
    vec3 total = vec3(0.0);
    for (int i = 0; i < N_LIGHTS; ++i) {
        vec3 e;
        vec3 l = light_towards(i, p, e);
        float n_l = dot(n, l);
        if (n_l <= 0.0) continue;
        vec3 h = normalize(l + v);
        vec3 f = fresnel_schlick(f0, clamp(dot(v, h), 0.0, 1.0));
        vec3 brdf = (1.0 - f) * diffuse_colour / PI;
        if (light_specular[i] != 0)
            brdf += f * ggx_distribution(clamp(dot(n, h), 0.0, 1.0), alpha) * smith_visibility(n_v, n_l, alpha);
        total += brdf * e * n_l * shadow_visibility(i, p, n, footprint);
    }
    return total;
}
