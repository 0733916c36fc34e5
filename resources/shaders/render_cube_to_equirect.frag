// Six rendered cube faces resampled to an equirect image: each pixel's camera-frame bearing (from
// engine.geometry.pixel_grid_bearings, one texel per pixel) picks the face it points into.
uniform sampler2D bearings;
uniform sampler2D face0;
uniform sampler2D face1;
uniform sampler2D face2;
uniform sampler2D face3;
uniform sampler2D face4;
uniform sampler2D face5;
uniform mat3 face_rot[6];     // view-to-camera rotation of each face
uniform float face_scale;     // tan(45°) / tan(half the face's field of view, guard band included)

out vec4 colour;

void main() {
    vec3 d = texelFetch(bearings, ivec2(gl_FragCoord.xy), 0).xyz;
    int best = 0;
    vec3 q = vec3(0.0, 0.0, 1.0);
    for (int k = 0; k < 6; ++k) {
        vec3 qk = transpose(face_rot[k]) * d;
        if (qk.z < q.z) { q = qk; best = k; }
    }
    vec2 st = 0.5 + 0.5 * face_scale * q.xy / -q.z;
    if (best == 0) colour = textureLod(face0, st, 0.0);
    else if (best == 1) colour = textureLod(face1, st, 0.0);
    else if (best == 2) colour = textureLod(face2, st, 0.0);
    else if (best == 3) colour = textureLod(face3, st, 0.0);
    else if (best == 4) colour = textureLod(face4, st, 0.0);
    else colour = textureLod(face5, st, 0.0);
}
