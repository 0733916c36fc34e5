// Stabilisation on the fly: sample the RAW equirect video frame along a rotated direction.
// (lighting/stabilise.py; conventions in docs/conventions.md.) Include after "#version 330 core".
//
//   uniform mat3 u_sample_rotation;   // lighting.stabilise.viewport_sampling_rotation(S_i) = S_iᵀ,
//                                     // S_i = L · R_wc,i (levelled world from camera, frame i).
//   GLSL mat3 is column-major: upload with
//       prog["u_sample_rotation"].write(np.ascontiguousarray(M.T, "f4").tobytes())   # M = S_iᵀ
//   (i.e. the bytes of S_i in numpy's row-major order).
//   uniform sampler2D u_raw_frame;    // the raw frame, numpy row 0 (v = 0, zenith) uploaded first;
//                                     // repeat_x = True (seam wraps), repeat_y = False, LINEAR.
//
// A world direction d (levelled world, y up) shows what the camera saw at bearing b = M · d.
// The numpy reference is lighting.stabilise.sample_raw_frame(frame, M, d); tests/test_stabilise.py
// renders this snippet and compares the two.

const float STAB_PI = 3.14159265358979323846;

// Unit bearing → normalised texture coordinates (s, t) = (u / W, v / H) of docs/conventions.md:
// λ = atan2(x, −z), φ = asin(y); u = W (λ + π) / 2π, v = H (π/2 − φ) / π. Texel centres sit at
// (i + 0.5) / W as in the conventions' pixel-centre rule.
vec2 stab_bearing_to_st(vec3 d) {
    vec3 n = normalize(d);
    float lon = atan(n.x, -n.z);
    float lat = asin(clamp(n.y, -1.0, 1.0));
    return vec2(lon / (2.0 * STAB_PI) + 0.5, 0.5 - lat / STAB_PI);
}

// Normalised texture coordinates → unit bearing (inverse of the above).
vec3 stab_st_to_bearing(vec2 st) {
    float lon = 2.0 * STAB_PI * st.x - STAB_PI;
    float lat = 0.5 * STAB_PI - STAB_PI * st.y;
    float cl = cos(lat);
    return vec3(cl * sin(lon), sin(lat), -cl * cos(lon));
}

// The raw frame seen along world direction d. textureLod level 0: no mip selection jump where
// s wraps from 1 to 0 at the seam (a derivative-based lookup would pick a blurry mip there).
vec4 stab_sample_raw(sampler2D raw_frame, mat3 sample_rotation, vec3 world_dir) {
    return textureLod(raw_frame, stab_bearing_to_st(sample_rotation * world_dir), 0.0);
}
