// Albedo of listed surface points (for the ground-truth point cloud's colours): the very function
// the renderer shades with. Texel k of pts holds (x, y, z, surface id); of aux (face axis, footprint).
uniform sampler2D pts;
uniform sampler2D aux;
out vec4 frag;

void main() {
    ivec2 ij = ivec2(gl_FragCoord.xy);
    vec4 a = texelFetch(pts, ij, 0);
    vec4 b = texelFetch(aux, ij, 0);
    int sid = int(a.w + 0.5);
    int axis = int(b.x + 0.5);
    vec3 alb = synth_albedo(a.xyz, face_q(a.xyz, sid, axis), sid, b.y);
    frag = vec4(alb, 1.0);
}
