// glTF metallic-roughness material inputs: five textures, each with its UV set, KHR_texture_transform
// matrix and wrap modes; sRGB decoding is done by the texture format (base colour, emissive).
#define TEX_BASE 0
#define TEX_MR 1
#define TEX_NORMAL 2
#define TEX_OCCLUSION 3
#define TEX_EMISSIVE 4

uniform int tex_coord[5];
uniform mat3 tex_uv[5];
uniform ivec2 tex_wrap[5];    // GL enums: 10497 repeat, 33071 clamp to edge, 33648 mirrored repeat

float wrap_coord(float x, int mode, float half_texel) {
    if (mode == 33071) return clamp(x, half_texel, 1.0 - half_texel);
    if (mode == 33648) return 1.0 - abs(mod(x, 2.0) - 1.0);
    // repeat: fract first, the sampler's own wrap does the rest (filtering across the edge); huge
    // UVs (MSAA extrapolation outside sub-pixel triangles) made llvmpipe's sampling stall for a minute.
    return fract(x);
}

vec4 material_texture(sampler2D tex, int k, vec2 uv0, vec2 uv1) {
    vec2 uv = (tex_uv[k] * vec3(tex_coord[k] == 1 ? uv1 : uv0, 1.0)).xy;
    vec2 dx = dFdx(uv);
    vec2 dy = dFdy(uv);
    vec2 half_texel = 0.5 / vec2(textureSize(tex, 0));
    vec2 st = vec2(wrap_coord(uv.x, tex_wrap[k].x, half_texel.x), wrap_coord(uv.y, tex_wrap[k].y, half_texel.y));
    return textureGrad(tex, st, dx, dy);
}
