// The last pass: each output pixel of a region composited from the footage, the objects and the ground
// plane's change, in linear light C = α·O + (1 − α)·B·(1 + Δ) (Tarko et al. 2019, eq. 5), encoded by the
// footage's camera response (engine.camera_response, what lighting.itm inverted); a pixel neither the objects nor the plane
// change is the footage's own code. With LAYERS defined it writes the layers instead: the objects
// (premultiplied linear RGBA) and Δ. Output pixels and bearings follow engine.geometry: equirect
// λ = 2π(u + ½)/W − π, φ = π/2 − π(v + ½)/H; PERSPECTIVE through view_rotation(yaw, pitch).
// What a frame does not need is compiled out (defines PERSPECTIVE, FACES or FLAT, PLANE, RESAMPLE,
// LAYERS; the plane's N_LIGHTS and LIGHT_KIND_i, N_OCCLUDERS, PLANE_SKY): a CPU rasteriser runs both sides
// of a branch and a loop's body at least once, so an unused path costs as much as a used one.
// render_brdf, render_ibl, render_lights, render_shadow and render_plane are prepended.
uniform ivec2 out_size;        // the whole output image
uniform ivec2 region_origin;   // its first column (wrapping at the seam) and top row
uniform int region_rows;
uniform ivec2 frag_origin;     // the region's bottom-left corner in the target
uniform mat3 view_rot;         // perspective: view → output frame
uniform float view_tan;        // perspective: tan(horizontal fov / 2)
uniform mat3 out_to_world;
uniform vec3 eye;              // the camera centre (world)

uniform sampler2D objects;     // FACES: the six cube faces side by side (tiles of face_texels²); FLAT: the view
uniform mat3 face_rot[6];      // view-to-output rotation of each face
uniform float face_scale;      // tan(45°) / tan(half the face's field of view, guard band included)
uniform float face_texels;
uniform vec4 face_valid[6];    // texel window (x0, y0, x1, y1) in a tile of what was drawn this frame (FLAT: [0])

#ifdef LAYERS
layout(location = 0) out vec4 layer_objects;
layout(location = 1) out vec4 layer_change;
#else
uniform sampler2D video;       // the footage (RGB8)
uniform sampler2D decode_lut;  // 256 × 1 RGB: code → linear light (engine.camera_response's table)
#ifdef ENCODE_LUT
uniform sampler2D encode_lut;  // N × 1 RGB: encoded value at linear light u⁴ (CameraResponse.encode_lut)
#endif
uniform int video_row0;        // without RESAMPLE: the footage's row in the texture's row 0
uniform mat3 out_to_camera;    // RESAMPLE: output bearing → the footage camera's bearing
layout(location = 0) out uvec4 codes;

uvec3 codes_of(vec3 v) {
    return uvec3(clamp(floor(255.0 * v + 0.5), 0.0, 255.0));
}

vec3 video_texel(ivec2 p, ivec2 size) {
    // engine.geometry.sample_equirect's padding: across a pole, the same row half a turn away
    if (p.y < 0) { p = ivec2(p.x - size.x / 2, 0); }
    else if (p.y >= size.y) { p = ivec2(p.x - size.x / 2, size.y - 1); }
    p.x -= size.x * int(floor(float(p.x) / float(size.x)));   // (GLSL's % is undefined for negatives)
    return texelFetch(video, p, 0).rgb;
}

uvec3 sample_video(vec3 d) {
    // bilinear as engine.geometry.sample_equirect (four fetches: its wrap at the seam and across the poles)
    ivec2 size = textureSize(video, 0);
    float lon = atan(d.x, -d.z);
    float lat = atan(d.y, length(d.xz));
    vec2 p = vec2((lon + PI) * float(size.x) / (2.0 * PI), (0.5 * PI - lat) * float(size.y) / PI) - 0.5;
    vec2 p0 = floor(p);
    vec2 f = p - p0;
    ivec2 i = ivec2(p0);
    vec3 top = mix(video_texel(i, size), video_texel(i + ivec2(1, 0), size), f.x);
    vec3 bottom = mix(video_texel(i + ivec2(0, 1), size), video_texel(i + ivec2(1, 1), size), f.x);
    return codes_of(mix(top, bottom, f.y));
}

vec3 decode(uvec3 c) {
    return vec3(texelFetch(decode_lut, ivec2(int(c.r), 0), 0).r, texelFetch(decode_lut, ivec2(int(c.g), 0), 0).g,
                texelFetch(decode_lut, ivec2(int(c.b), 0), 0).b);
}

uvec3 encode(vec3 lin) {
    vec3 y = clamp(lin, 0.0, 1.0);
#ifdef ENCODE_LUT
    float n = float(textureSize(encode_lut, 0).x);
    vec3 x = (pow(y, vec3(0.25)) * (n - 1.0) + 0.5) / n;      // texel centres at u = i / (n − 1)
    vec3 e = vec3(texture(encode_lut, vec2(x.r, 0.5)).r, texture(encode_lut, vec2(x.g, 0.5)).g,
                  texture(encode_lut, vec2(x.b, 0.5)).b);
#else
    vec3 e = mix(12.92 * y, 1.055 * pow(max(y, vec3(0.0031308)), vec3(1.0 / 2.4)) - 0.055,
                 greaterThan(y, vec3(0.0031308)));
#endif
    return uvec3(clamp(floor(255.0 * e + 0.5), 0.0, 255.0));
}
#endif

#ifdef FACES
vec4 face_lookup(vec3 d) {
    int best = 0;
    vec3 q = vec3(0.0, 0.0, 1.0);
    for (int k = 0; k < 6; ++k) {
        vec3 qk = transpose(face_rot[k]) * d;
        if (qk.z < q.z) { q = qk; best = k; }
    }
    vec2 t = (0.5 + 0.5 * face_scale * q.xy / -q.z) * face_texels;
    vec4 w = face_valid[best];
    vec2 tile = vec2(float(best % 3), float(best / 3)) * face_texels;   // views.CUBE_FACES order, 3 × 2
    vec4 o = textureLod(objects, (tile + t) / (vec2(3.0, 2.0) * face_texels), 0.0);
    return (t.x < w.x || t.y < w.y || t.x > w.z || t.y > w.w) ? vec4(0.0) : o;
}
#endif

void main() {
    ivec2 frag = ivec2(gl_FragCoord.xy) - frag_origin;
    int col = (region_origin.x + frag.x) % out_size.x;
    int row = region_origin.y + region_rows - 1 - frag.y;
    vec2 uv = vec2(float(col), float(row)) + 0.5;
#ifdef PERSPECTIVE
    float aspect = float(out_size.y) / float(out_size.x);
    vec3 d = view_rot * normalize(vec3((2.0 * uv.x / float(out_size.x) - 1.0) * view_tan,
                                       (1.0 - 2.0 * uv.y / float(out_size.y)) * view_tan * aspect, -1.0));
#else
    float lon = 2.0 * PI * uv.x / float(out_size.x) - PI;
    float lat = 0.5 * PI - PI * uv.y / float(out_size.y);
    vec3 d = vec3(cos(lat) * sin(lon), sin(lat), -cos(lat) * cos(lon));
#endif
    vec4 obj = vec4(0.0);
#if defined(FACES)
    obj = face_lookup(d);
#elif defined(FLAT)
    ivec2 at = ivec2(col, out_size.y - 1 - row);          // the view's texel (rows bottom first)
    vec2 t = vec2(at) + 0.5;
    vec4 win = face_valid[0];
    obj = (t.x >= win.x && t.y >= win.y && t.x <= win.z && t.y <= win.w) ? texelFetch(objects, at, 0) : vec4(0.0);
#endif

    vec3 change = vec3(0.0);
#ifdef PLANE
    // the ray meets the plane: derivatives taken before any branch (the shadow filter's footprint)
    vec3 w = out_to_world * d;
    bool down = w.y < -1e-6;
    vec3 p = eye + (down ? (floor_y - eye.y) / w.y : 0.0) * w;
    float footprint = max(length(dFdx(p)), length(dFdy(p)));
    if (down && p.x >= plane_rect.x && p.x <= plane_rect.z && p.z >= plane_rect.y && p.z <= plane_rect.w)
        change = plane_change(p, footprint);
#endif

#ifdef LAYERS
    layer_objects = obj;
    layer_change = vec4(change, 1.0);
#else
#ifdef RESAMPLE
    uvec3 bg = sample_video(out_to_camera * d);
#else
    uvec3 bg = codes_of(texelFetch(video, ivec2(col, row - video_row0), 0).rgb);
#endif
#if defined(FACES) || defined(FLAT) || defined(PLANE)
    if (obj.a <= 0.0 && all(equal(change, vec3(0.0)))) {
        codes = uvec4(bg, 255u);
    } else {
        vec3 background = decode(bg) * max(1.0 + change, vec3(0.0));
        codes = uvec4(encode(obj.rgb + (1.0 - obj.a) * background), 255u);
    }
#else
    codes = uvec4(bg, 255u);                  // nothing over the footage here
#endif
#endif
}
