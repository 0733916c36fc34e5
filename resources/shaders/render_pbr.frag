// glTF metallic-roughness shading in linear light (render_brdf, render_material, render_ibl,
// render_lights, render_shadow and render_punctual are prepended). Output: premultiplied linear RGBA, alpha = coverage.
// Compiled per material and frame (object_pass.py): USE_TEX_BASE, USE_TEX_MR, USE_NORMAL_MAP, USE_TEX_OCCLUSION,
// USE_TEX_EMISSIVE, ALPHA_MASK or ALPHA_BLEND (else opaque), PROBE, PROBE_B, N_LIGHTS and LIGHT_KIND_i.
in vec3 v_world;
in vec3 v_normal;
in vec4 v_tangent;
in vec2 v_uv0;
in vec2 v_uv1;
in vec4 v_colour;

uniform sampler2D tex_base;
uniform sampler2D tex_mr;
uniform sampler2D tex_normal;
uniform sampler2D tex_occlusion;
uniform sampler2D tex_emissive;

uniform vec4 base_colour_factor;
uniform float metallic_factor;
uniform float roughness_factor;
uniform vec3 emissive_factor;
uniform float alpha_cutoff;
uniform float normal_scale;
uniform float occlusion_strength;
uniform vec3 tint;                // material overrides (engine.project.Material)
uniform float override_roughness; // < 0: none
uniform float override_metallic;
uniform vec3 cam_pos;

out vec4 frag_colour;

void main() {
    float footprint = max(length(dFdx(v_world)), length(dFdy(v_world)));   // before any discard
    vec4 base = base_colour_factor * v_colour;
#ifdef USE_TEX_BASE
    base *= material_texture(tex_base, TEX_BASE, v_uv0, v_uv1);
#endif
    base.rgb *= tint;
    float alpha = base.a;
#if defined(ALPHA_MASK)
    if (alpha < alpha_cutoff) discard;
    alpha = 1.0;
#elif !defined(ALPHA_BLEND)
    alpha = 1.0;
#endif

    float metallic = metallic_factor;
    float roughness = roughness_factor;
#ifdef USE_TEX_MR
    vec4 mr = material_texture(tex_mr, TEX_MR, v_uv0, v_uv1);
    roughness *= mr.g;
    metallic *= mr.b;
#endif
    if (override_roughness >= 0.0) roughness = override_roughness;
    if (override_metallic >= 0.0) metallic = override_metallic;
    roughness = clamp(roughness, 0.0, 1.0);
    metallic = clamp(metallic, 0.0, 1.0);

    vec3 n = normalize(v_normal);
    if (!gl_FrontFacing) n = -n;      // double-sided: the back face is lit as its own side
#ifdef USE_NORMAL_MAP
    vec3 t = normalize(v_tangent.xyz - n * dot(n, v_tangent.xyz));
    vec3 b = cross(n, t) * (v_tangent.w < 0.0 ? -1.0 : 1.0);
    if (!gl_FrontFacing) b = -b;
    vec3 tn = material_texture(tex_normal, TEX_NORMAL, v_uv0, v_uv1).xyz * 2.0 - 1.0;
    tn.xy *= normal_scale;
    n = normalize(mat3(t, b, n) * tn);
#endif
    vec3 v = normalize(cam_pos - v_world);
    float n_v = clamp(dot(n, v), 1e-4, 1.0);
    vec3 diffuse_colour = base.rgb * (1.0 - metallic);
    vec3 f0 = mix(vec3(0.04), base.rgb, metallic);

    float ao = 1.0;
#ifdef USE_TEX_OCCLUSION
    ao = 1.0 + occlusion_strength * (material_texture(tex_occlusion, TEX_OCCLUSION, v_uv0, v_uv1).r - 1.0);
#endif
    vec3 colour = ao * image_based_light(n, v, n_v, roughness, diffuse_colour, f0)
                + punctual_lights(v_world, n, v, n_v, roughness * roughness, diffuse_colour, f0, footprint);
    vec3 emissive = emissive_factor;
#ifdef USE_TEX_EMISSIVE
    emissive *= material_texture(tex_emissive, TEX_EMISSIVE, v_uv0, v_uv1).rgb;
#endif
    colour += emissive;
    frag_colour = vec4(colour * alpha, alpha);
}
