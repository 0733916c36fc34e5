// Equirectangular ray caster of the synthetic room (linear HDR radiance out).
// Pixel (i, j) has its centre at (i + 0.5, j + 0.5); the framebuffer row read back first is
// image row 0, so v = gl_FragCoord.y directly (no flip). Per docs/conventions.md:
//   λ = 2πu/W − π,  φ = π/2 − πv/H,  d_cam = (cos φ sin λ, sin φ, −cos φ cos λ),  d = R_wc d_cam.
// Output: rgb = mean radiance of spp×spp stratified rays, a = nearest hit distance (m).

uniform mat3 R_wc;
uniform vec3 cam_c;
uniform vec2 img_size;       // W, H
uniform int spp;             // rays per pixel side
uniform float pix_angle;     // angular spacing of the rays (rad), for texture filtering

// window (a rectangle in one wall)
uniform int win_axis;        // 0: wall ⟂ x, 2: wall ⟂ z
uniform vec3 win_amask;      // unit vector of win_axis
uniform vec3 win_hmask;      // unit vector of the wall's horizontal axis (2 − win_axis)
uniform float win_side;      // ±1: the wall at room_hi (+1) or room_lo (−1)
uniform float win_plane;     // wall coordinate
uniform vec4 win_rect;       // h0, h1 (along the other horizontal axis), y0, y1

// light
const int light_type = LIGHT_TYPE;   // 0 sun, 1 lamp (a compile-time constant: llvmpipe runs both
                                     // sides of a branch, so the other light's code is compiled out)
uniform vec3 sky_zenith;
uniform vec3 sky_horizon;
uniform vec3 sky_ground;
uniform vec3 sun_dir;        // unit, toward the sun
uniform vec3 sun_irr;        // irradiance at normal incidence
uniform float sun_r;         // rendered angular radius (≥ true radius: energy-conserving prefilter)
uniform vec3 sun_peak;       // radiance at the disc centre
uniform int sun_smooth;      // 0 uniform disc, 1 smooth kernel (1 − θ²/r²)²
uniform vec3 lamp_pos;
uniform float lamp_r;
uniform vec3 lamp_I;         // radiant intensity (W/sr)
uniform vec3 lamp_L;         // radiance of the lamp surface
uniform sampler2D amb_map;   // the room's indirect irradiance by surface normal (equirect, world frame)
uniform int hide_emitters;   // 1 while gathering it: the sun disc, the lamp and markers are direct light

#if N_MARKERS > 0
uniform vec4 markers[N_MARKERS];     // xyz, radius (test-only emissive spheres)
uniform float marker_L[N_MARKERS];
#endif

out vec4 frag;

struct Hit { float t; int sid; int axis; vec3 n; vec3 l; };   // l: hit in the surface's local frame

uniform vec3 box_ol[MAX_BOXES];   // the camera centre in each box's local frame (set per frame)

// nearest surface from the camera centre o: the room's exit face or a box; sid −1 = the window
Hit trace(vec3 o, vec3 d) {
    vec3 inv = 1.0 / d;
    vec3 ta = (room_lo - o) * inv;
    vec3 tb = (room_hi - o) * inv;
    vec3 tf = max(ta, tb);
    Hit h;
    h.t = min(min(tf.x, tf.y), tf.z);
    h.axis = (tf.x <= tf.y && tf.x <= tf.z) ? 0 : (tf.y <= tf.z ? 1 : 2);
    vec3 e = vec3(equal(ivec3(h.axis), ivec3(0, 1, 2)));
    float side = dot(d, e) > 0.0 ? 1.0 : -1.0;
    h.sid = (h.axis == 1) ? (side > 0.0 ? 1 : 0) : (h.axis == 0 ? (side > 0.0 ? 3 : 2) : (side > 0.0 ? 5 : 4));
    h.n = -side * e;
    if (h.axis == win_axis && side == win_side) {
        vec3 x = o + h.t * d;
        float a = dot(x, win_hmask);
        if (a > win_rect.x && a < win_rect.y && x.y > win_rect.z && x.y < win_rect.w) h.sid = -1;
    }
    h.l = o + h.t * d;                    // room faces: local = world
    int best = -1;
    vec3 b_tn3 = vec3(0.0), b_dl = vec3(1.0), b_ol = vec3(0.0);
    vec2 b_cs = vec2(1.0, 0.0);
    for (int i = 0; i < N_BOXES; i++) {
        vec4 cc = box_cc[i];
        vec4 hs = box_hs[i];
        vec3 ol = box_ol[i];
        vec3 dl = to_local(d, cc, hs.w);
        vec3 il = 1.0 / dl;
        vec3 t0 = (-hs.xyz - ol) * il;
        vec3 t1 = (hs.xyz - ol) * il;
        vec3 tn3 = min(t0, t1);
        vec3 tf3 = max(t0, t1);
        float tn = max(max(tn3.x, tn3.y), tn3.z);
        float tfar = min(min(tf3.x, tf3.y), tf3.z);
        if (tn <= tfar && tn > 1e-4 && tn < h.t) {
            h.t = tn; best = i; b_tn3 = tn3; b_dl = dl; b_ol = ol; b_cs = vec2(cc.w, hs.w);
        }
    }
    if (best >= 0) {
        int ax = (b_tn3.x >= b_tn3.y && b_tn3.x >= b_tn3.z) ? 0 : (b_tn3.y >= b_tn3.z ? 1 : 2);
        vec3 el = vec3(equal(ivec3(ax), ivec3(0, 1, 2)));
        vec3 nl = (dot(b_dl, el) > 0.0 ? -1.0 : 1.0) * el;
        h.n = to_world_dir(nl, b_cs.x, b_cs.y);
        h.axis = ax;
        h.sid = 6 + best;
        h.l = b_ol + h.t * b_dl;
    }
    return h;
}

// any box between p and p + tmax·d?
bool occluded(vec3 p, vec3 d, float tmax) {
    for (int i = 0; i < N_BOXES; i++) {
        vec4 cc = box_cc[i];
        vec4 hs = box_hs[i];
        vec3 ol = to_local(p - cc.xyz, cc, hs.w);
        vec3 il = 1.0 / to_local(d, cc, hs.w);
        vec3 t0 = (-hs.xyz - ol) * il;
        vec3 t1 = (hs.xyz - ol) * il;
        vec3 tn3 = min(t0, t1);
        vec3 tf3 = max(t0, t1);
        float tn = max(max(tn3.x, tn3.y), tn3.z);
        float tfar = min(min(tf3.x, tf3.y), tf3.z);
        if (tn <= tfar && tfar > 0.0 && tn < tmax) return true;
    }
    return false;
}

float sphere_t(vec3 o, vec3 d, vec3 c, float r) {
    vec3 w = o - c;
    float b = dot(w, d);
    float disc = b * b - (dot(w, w) - r * r);
    if (disc < 0.0) return 1e30;
    float t = -b - sqrt(disc);
    return t > 1e-4 ? t : 1e30;
}

vec3 sky(vec3 d) {
    vec3 c = d.y >= 0.0 ? mix(sky_horizon, sky_zenith, sqrt(d.y)) : sky_ground;
    if (light_type == 0 && hide_emitters == 0) {
        float ct = dot(d, sun_dir);
        if (ct > 0.0) {
            float st = length(cross(d, sun_dir));   // sin θ ≈ θ, accurate near the sun
            if (st < sun_r) {
                if (sun_smooth == 1) {
                    float x = 1.0 - (st * st) / (sun_r * sun_r);
                    c += sun_peak * x * x;
                } else {
                    c += sun_peak;
                }
            }
        }
    }
    return c;
}

vec3 shade(vec3 o, vec3 d, out float depth) {
    Hit h = trace(o, d);
    float tm = 1e30;
    float mL = 0.0;
#if N_MARKERS > 0
    for (int i = 0; i < N_MARKERS * (1 - hide_emitters); i++) {
        float t = sphere_t(o, d, markers[i].xyz, markers[i].w);
        if (t < tm) { tm = t; mL = marker_L[i]; }
    }
#endif
    if (light_type == 1 && hide_emitters == 0) {
        float t = sphere_t(o, d, lamp_pos, lamp_r);
        if (t < tm && t < h.t) { depth = t; return lamp_L; }
    }
    if (tm < h.t) { depth = tm; return vec3(mL); }
    depth = h.t;
    if (h.sid < 0) return sky(d);

    vec3 p = o + h.t * d;
    float cosi = abs(dot(h.n, d));
    float fp = h.t * pix_angle / max(cosi, 0.25);
    vec3 alb = synth_albedo(p, face_q_local(h.l, h.axis), h.sid, fp);

    // indirect light (the room's surfaces and the sky through the window), without visibility
    vec3 E = textureLod(amb_map, vec2(atan(h.n.x, -h.n.z) / (2.0 * PI) + 0.5,
                                      acos(clamp(h.n.y, -1.0, 1.0)) / PI), 0.0).rgb;
    vec3 ps = p + h.n * 1e-3;
    if (light_type == 0) {
        float ndl = dot(h.n, sun_dir);
        float dp = dot(sun_dir, win_amask);
        if (ndl > 0.0 && dp * win_side > 0.0) {
            float tw = (win_plane - dot(ps, win_amask)) / dp;
            vec3 x = ps + tw * sun_dir;
            float a = dot(x, win_hmask);
            if (a > win_rect.x && a < win_rect.y && x.y > win_rect.z && x.y < win_rect.w
                && !occluded(ps, sun_dir, tw)) {
                E += sun_irr * ndl;
            }
        }
    } else {
        vec3 l = lamp_pos - ps;
        float dl2 = dot(l, l);
        float dist = sqrt(dl2);
        l /= dist;
        float ndl = dot(h.n, l);
        if (ndl > 0.0 && !occluded(ps, l, dist - lamp_r)) E += lamp_I * (ndl / dl2);
    }
    return alb * E * (1.0 / PI);
}

void main() {
    vec3 acc = vec3(0.0);
    float dmin = 1e30;
    float inv_s = 1.0 / float(spp);
    vec2 base = gl_FragCoord.xy - 0.5;     // (i, j)
    for (int sy = 0; sy < spp; sy++) {
        for (int sx = 0; sx < spp; sx++) {
            vec2 uv = base + (vec2(sx, sy) + 0.5) * inv_s;
            float lam = 2.0 * PI * uv.x / img_size.x - PI;
            float phi = 0.5 * PI - PI * uv.y / img_size.y;
            float cp = cos(phi);
            vec3 dc = vec3(cp * sin(lam), sin(phi), -cp * cos(lam));
            vec3 d = normalize(R_wc * dc);
            float depth;
            acc += shade(cam_c, d, depth);
            dmin = min(dmin, depth);
        }
    }
    frag = vec4(acc * (inv_s * inv_s), dmin);
}
