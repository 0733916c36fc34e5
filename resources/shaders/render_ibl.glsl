// Image-based light from the shot's probes: specular from the GGX mip chain of up to two probes (equirect,
// world-aligned, mip level linear in roughness), diffuse from SH9 irradiance, combined with the split-sum
// lookup table and the multiple-scattering energy compensation of Fdez-Agüera (2019), so a white
// dielectric under a uniform probe of radiance L returns L.
uniform sampler2D ggx_a;
uniform sampler2D ggx_b;
uniform float ggx_top_a;      // highest mip level (roughness 1)
uniform float ggx_top_b;
uniform float probe_b_weight; // cross-fade towards the second probe
uniform vec3 sh9[9];          // radiance coefficients (lighting.sh order), already blended
uniform sampler2D brdf_lut;   // (N·V, roughness) → (A, B)

vec3 equirect_lookup(sampler2D tex, vec3 d, float lod) {
    // docs/conventions.md: λ = atan2(x, −z), φ = asin(y); u = (λ + π) / 2π, v = (π/2 − φ) / π
    vec2 st = vec2(atan(d.x, -d.z) / (2.0 * PI) + 0.5, acos(clamp(d.y, -1.0, 1.0)) / PI);
    return textureLod(tex, st, lod).rgb;
}

vec3 prefiltered_radiance(vec3 r, float roughness) {
    vec3 a = equirect_lookup(ggx_a, r, roughness * ggx_top_a);
#ifdef PROBE_B
    a = mix(a, equirect_lookup(ggx_b, r, roughness * ggx_top_b), probe_b_weight);
#endif
    return a;
}

vec3 sh_irradiance(vec3 n) {
    // E(n) = Σ Â_l L_lm Y_lm(n), Ramamoorthi & Hanrahan; Â = π, 2π/3, π/4
    const float c0 = 0.282094791773878, c1 = 0.488602511902920, c2 = 1.092548430592079;
    const float c3 = 0.315391565252520, c4 = 0.546274215296040;
    vec3 e = PI * c0 * sh9[0]
           + (2.0 * PI / 3.0) * c1 * (n.y * sh9[1] + n.z * sh9[2] + n.x * sh9[3])
           + (PI / 4.0) * (c2 * n.x * n.y * sh9[4] + c2 * n.y * n.z * sh9[5]
                           + c3 * (3.0 * n.z * n.z - 1.0) * sh9[6] + c2 * n.x * n.z * sh9[7]
                           + c4 * (n.x * n.x - n.y * n.y) * sh9[8]);
    return max(e, vec3(0.0));
}

vec3 image_based_light(vec3 n, vec3 v, float n_v, float roughness, vec3 diffuse_colour, vec3 f0) {
#ifndef PROBE
    return vec3(0.0);
#else
    vec2 ab = texture(brdf_lut, vec2(n_v, roughness)).rg;
    vec3 fr = max(vec3(1.0 - roughness), f0) - f0;              // roughness-dependent Fresnel
    vec3 k_s = f0 + fr * pow(1.0 - n_v, 5.0);
    vec3 fss_ess = k_s * ab.x + ab.y;                           // single scattering
    float e_ms = 1.0 - (ab.x + ab.y);
    vec3 f_avg = f0 + (1.0 - f0) / 21.0;
    vec3 fms_ems = e_ms * fss_ess * f_avg / (1.0 - f_avg * e_ms);  // multiple scattering
    vec3 k_d = diffuse_colour * (1.0 - fss_ess - fms_ems);
    vec3 specular = fss_ess * prefiltered_radiance(reflect(-v, n), roughness);
    return specular + (fms_ems + k_d) * sh_irradiance(n) / PI;
#endif
}
