#version 430 core
// Foveated resolution, the periphery's minor Gaussian blur, run at the periphery's own (low)
// resolution: the 3x3 binomial kernel [1 2 1]^T [1 2 1] / 16 (a Gaussian of sigma 1/sqrt(2)
// low-resolution pixel), edges clamped. Nine exact texel fetches (on llvmpipe cheaper than four
// bilinear taps, and without the 8-bit quantisation of bilinear weights). Whole-vec4
// arithmetic: llvmpipe's sampling takes a slower path for swizzled .rgb fetches (measured).
// The full-resolution upsampling (composite.frag) is then one bilinear tap.
uniform sampler2D u_image;   // the low-resolution lit image (alpha 1)

out vec4 f_color;

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    ivec2 hi = textureSize(u_image, 0) - 1;
    vec4 s = vec4(0.0);
    for (int j = -1; j <= 1; ++j) {
        for (int i = -1; i <= 1; ++i) {
            float w = float((2 - abs(i)) * (2 - abs(j)));
            s += w * texelFetch(u_image, clamp(p + ivec2(i, j), ivec2(0), hi), 0);
        }
    }
    f_color = s / 16.0;
}
