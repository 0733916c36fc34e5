// Synthetic room: scene uniforms, analytic ray casting, procedural albedo.
// Shared by synth_render.frag and synth_albedo.frag (prepended after the #version line).
// World frame (docs/conventions.md): right-handed, y up, metres, floor y = 0.
// A box with yaw ψ maps local → world as  world = c + R_y(ψ)·local,
// R_y(ψ) = [[cos ψ, 0, sin ψ], [0, 1, 0], [−sin ψ, 0, cos ψ]].

#define MAX_BOXES 24
#define MAX_MARKERS 16
#define N_SURF (6 + MAX_BOXES)
#define PI 3.14159265358979

uniform vec3 room_lo;
uniform vec3 room_hi;
// N_BOXES (the scene's box count) and N_MARKERS are compile-time constants defined by the
// renderer: llvmpipe executes both sides of every branch, so fixed loops are much cheaper.
uniform vec4 box_cc[MAX_BOXES];   // centre xyz, cos(yaw)
uniform vec4 box_hs[MAX_BOXES];   // half size xyz, sin(yaw)

// materials: 0 floor, 1 ceiling, 2 x−, 3 x+, 4 z−, 5 z+, 6.. boxes
uniform vec4 surf_base[N_SURF];   // linear albedo rgb, fbm scale (1/m)
uniform vec4 surf_accent[N_SURF]; // accent rgb, spot cell (m)
uniform vec4 surf_pat[N_SURF];    // poster cell (m), poster probability, streak strength, seed

// ---------------------------------------------------------------------------------------------
// hashing and noise

float hash13(uvec3 q) {
    q *= uvec3(1597334673u, 3812015801u, 2798796415u);
    uint n = (q.x ^ q.y ^ q.z) * 1597334673u;
    return float(n) * (1.0 / 4294967296.0);
}

vec3 hash33(uvec3 v) {  // pcg3d (Jarzynski & Olano 2020)
    v = v * 1664525u + 1013904223u;
    v.x += v.y * v.z; v.y += v.z * v.x; v.z += v.x * v.y;
    v ^= v >> 16u;
    v.x += v.y * v.z; v.y += v.z * v.x; v.z += v.x * v.y;
    return vec3(v) * (1.0 / 4294967296.0);
}

float vnoise(vec3 p) {
    vec3 i = floor(p);
    vec3 f = p - i;
    vec3 u = f * f * (3.0 - 2.0 * f);
    uvec3 b = uvec3(ivec3(i));
    float a000 = hash13(b);
    float a100 = hash13(b + uvec3(1u, 0u, 0u));
    float a010 = hash13(b + uvec3(0u, 1u, 0u));
    float a110 = hash13(b + uvec3(1u, 1u, 0u));
    float a001 = hash13(b + uvec3(0u, 0u, 1u));
    float a101 = hash13(b + uvec3(1u, 0u, 1u));
    float a011 = hash13(b + uvec3(0u, 1u, 1u));
    float a111 = hash13(b + uvec3(1u, 1u, 1u));
    float x00 = mix(a000, a100, u.x), x10 = mix(a010, a110, u.x);
    float x01 = mix(a001, a101, u.x), x11 = mix(a011, a111, u.x);
    return mix(mix(x00, x10, u.y), mix(x01, x11, u.y), u.z);
}

const mat3 OCT_ROT = mat3(0.00, 0.80, 0.60, -0.80, 0.36, -0.48, -0.60, -0.48, 0.64);

// fbm in [0, 1] (mean 0.5); octaves finer than the footprint fade to their mean and stop.
// fpf = footprint (m) × base frequency (1/m).
float fbm(vec3 p, float fpf) {
    float sum = 0.0;
    float used = 0.0;
    float amp = 0.5;
    float f = 1.0;
    for (int i = 0; i < 5; i++) {
        float w = clamp(2.0 - 4.0 * fpf * f, 0.0, 1.0);
        if (w <= 0.0) break;
        sum += amp * mix(0.5, vnoise(p), w);
        used += amp;
        amp *= 0.5;
        f *= 2.03;
        p = OCT_ROT * p * 2.03;
    }
    return (sum + 0.5 * (0.96875 - used)) * (1.0 / 0.96875);  // skipped octaves → their mean
}

// ---------------------------------------------------------------------------------------------
// box-local frames

vec3 to_local(vec3 w, vec4 cc, float s) {
    return vec3(cc.w * w.x - s * w.z, w.y, s * w.x + cc.w * w.z);
}

vec3 to_world_dir(vec3 l, float c, float s) {
    return vec3(c * l.x + s * l.z, l.y, -s * l.x + c * l.z);
}

// 2-D face coordinates (m) from a point in the surface's local frame (world for room faces):
// vertical faces give (horizontal, height), horizontal faces (x, z).
vec2 face_q_local(vec3 l, int axis) {
    return axis == 0 ? l.zy : (axis == 2 ? l.xy : l.xz);
}

vec2 face_q(vec3 p, int sid, int axis) {
    vec3 l = p;
    if (sid >= 6) {
        int b = sid - 6;
        l = to_local(p - box_cc[b].xyz, box_cc[b], box_hs[b].w);
    }
    return face_q_local(l, axis);
}

// ---------------------------------------------------------------------------------------------
// procedural albedo: fbm brightness, fbm stains, wood streaks, cell spots, posters

vec3 synth_albedo(vec3 p, vec2 q, int sid, float fp) {
    vec4 A = surf_base[sid];
    vec4 B = surf_accent[sid];
    vec4 C = surf_pat[sid];
    float seed = C.w;
    float n = fbm(p * A.w + vec3(seed, 0.37 * seed, 0.71 * seed), fp * A.w);
    vec3 col = A.rgb * (0.35 + 1.3 * n);

    // wood-grain streaks warped by the fbm (fade out when the footprint is too coarse)
    if (C.z > 0.0) {
        float fs = 55.0;
        float fade = clamp(1.5 - 2.0 * fp * fs, 0.0, 1.0);
        float st = 0.5 + 0.5 * sin(q.x * fs + n * 30.0 + seed);
        col *= 1.0 + C.z * fade * (0.9 * st * st - 0.45);
    }
    // stains: high fbm values become the accent colour
    float stain = smoothstep(0.66, 0.70, n);
    col = mix(col, B.rgb, 0.85 * stain);

    vec2 qs = q + vec2(0.173 * seed, 0.311 * seed);
    // spots on a jittered cell grid (each spot stays inside its cell)
    {
        float cs = B.w;
        vec2 g = qs / cs;
        vec2 ci = floor(g);
        vec2 f = g - ci;
        vec3 r = hash33(uvec3(ivec3(ivec2(ci), int(seed) * 7 + sid)));
        if (r.x < 0.5) {
            vec2 cen = 0.3 + 0.4 * r.yz;
            float rad = 0.07 + 0.36 * r.x;
            float w = max(fp / cs, 1e-3);
            float a = 1.0 - smoothstep(rad - w, rad + w, length(f - cen));
            a *= clamp(2.0 - 4.0 * w / rad, 0.0, 1.0);
            vec3 sc = (fract(r.y * 7.31) < 0.5) ? B.rgb * 0.6 : vec3(0.75) * (0.6 + 0.4 * r.zyx);
            col = mix(col, sc, 0.9 * a);
        }
    }
    // posters / rugs: random rectangles with random "text lines"
    {
        float pc = C.x;
        vec2 g = qs / pc + 0.5;
        vec2 ci = floor(g);
        vec2 f = g - ci;
        vec3 r = hash33(uvec3(ivec3(ivec2(ci), int(seed) * 13 + 5 + sid)));
        if (r.x < C.y) {
            vec3 r2 = hash33(uvec3(ivec3(ivec2(ci) + ivec2(101, 7), int(seed) + 3)));
            vec2 lo = 0.05 + 0.25 * r.yz;
            vec2 hi = 0.95 - 0.25 * r2.xy;
            float w = max(fp / pc, 1e-3);
            vec2 in_lo = smoothstep(lo - w, lo + w, f);
            vec2 in_hi = 1.0 - smoothstep(hi - w, hi + w, f);
            float a = in_lo.x * in_lo.y * in_hi.x * in_hi.y;
            if (a > 0.0) {
                vec3 pcol = r2 * r2 * 0.8 + 0.03;
                vec2 pf = (f - lo) / (hi - lo);
                float rows = 5.0 + floor(r2.z * 6.0);
                float row = floor(pf.y * rows);
                vec3 rr = hash33(uvec3(ivec3(ivec2(ci), int(row) + 977)));
                float wr = w / (hi.x - lo.x);
                float wy = w * rows / (hi.y - lo.y);
                float fy = fract(pf.y * rows);
                float bar = smoothstep(0.15 - wy, 0.15 + wy, fy) * (1.0 - smoothstep(0.75 - wy, 0.75 + wy, fy))
                          * (1.0 - smoothstep(rr.x - wr, rr.x + wr, pf.x))
                          * smoothstep(0.08 - wr, 0.08 + wr, pf.x);
                bar *= clamp(2.0 - 4.0 * wy, 0.0, 1.0);
                vec3 tcol = (dot(pcol, vec3(0.33)) > 0.25) ? pcol * 0.08 : vec3(0.8) * rr.zyx;
                pcol = mix(pcol, tcol, bar * (rr.y < 0.8 ? 1.0 : 0.0));
                col = mix(col, pcol, a);
            }
        }
    }
    return clamp(col, 0.005, 0.95);
}
