// glTF mesh vertices to world space: GPU skinning from a joint-matrix texture, then the model matrix.
in vec3 in_position;
in vec3 in_normal;
in vec4 in_tangent;
in vec2 in_uv0;
in vec2 in_uv1;
in vec4 in_colour;
in vec4 in_joints;
in vec4 in_weights;

uniform mat4 model;           // model-to-world (object · node; object alone for a skinned mesh)
uniform mat4 view_proj;       // world to clip
uniform sampler2D joint_tex;  // row j: the 4 columns of joint matrix j (RGBA32F)
uniform int has_colours;

out vec3 v_world;
out vec3 v_normal;
out vec4 v_tangent;
out vec2 v_uv0;
out vec2 v_uv1;
out vec4 v_colour;

mat4 joint_matrix(float j) {
    int row = int(j + 0.5);
    return mat4(texelFetch(joint_tex, ivec2(0, row), 0), texelFetch(joint_tex, ivec2(1, row), 0),
                texelFetch(joint_tex, ivec2(2, row), 0), texelFetch(joint_tex, ivec2(3, row), 0));
}

void main() {
    mat4 m = model;
#ifdef SKINNED
    m = model * (in_weights.x * joint_matrix(in_joints.x) + in_weights.y * joint_matrix(in_joints.y)
                 + in_weights.z * joint_matrix(in_joints.z) + in_weights.w * joint_matrix(in_joints.w));
#endif
    vec4 world = m * vec4(in_position, 1.0);
    mat3 linear = mat3(m);
    v_world = world.xyz;
    v_normal = transpose(inverse(linear)) * in_normal;
    v_tangent = vec4(linear * in_tangent.xyz, in_tangent.w);
    v_uv0 = in_uv0;
    v_uv1 = in_uv1;
    v_colour = has_colours != 0 ? in_colour : vec4(1.0);
    gl_Position = view_proj * world;
}
