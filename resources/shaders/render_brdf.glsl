// The specular microfacet terms (GGX distribution, height-correlated Smith visibility, Schlick Fresnel)
// and the constants the shading shares. alpha = roughness² (glTF's perceptual roughness).
const float PI = 3.14159265358979;

float ggx_distribution(float n_h, float alpha) {
    float a2 = alpha * alpha;
    float t = n_h * n_h * (a2 - 1.0) + 1.0;
    return a2 / (PI * t * t);
}

float smith_visibility(float n_v, float n_l, float alpha) {
    float a2 = alpha * alpha;
    float gv = n_l * sqrt(n_v * n_v * (1.0 - a2) + a2);
    float gl = n_v * sqrt(n_l * n_l * (1.0 - a2) + a2);
    return 0.5 / max(gv + gl, 1e-7);
}

vec3 fresnel_schlick(vec3 f0, float v_h) {
    return f0 + (1.0 - f0) * pow(clamp(1.0 - v_h, 0.0, 1.0), 5.0);
}
