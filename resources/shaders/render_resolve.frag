// A multisampled view resolved into its tile of the cube faces' atlas: the mean of its N_SAMPLES samples
// (what a framebuffer blit does), at the texel ``offset`` below this fragment.
uniform sampler2DMS samples;
uniform ivec2 offset;
out vec4 colour;

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy) - offset;
    vec4 sum = vec4(0.0);
    for (int i = 0; i < N_SAMPLES; ++i) sum += texelFetch(samples, p, i);
    colour = sum / float(N_SAMPLES);
}
