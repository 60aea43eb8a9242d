#version 430 core
// Foveated resolution, the periphery's minor Gaussian blur, run at the periphery's own (low)
// resolution: the mean of four bilinear taps at (+-1/2, +-1/2) texel from this texel's
// centre. Each tap averages a 2x2 block with equal weights, so the four together are the 3x3
// binomial kernel [1 2 1]^T [1 2 1] / 16 (a Gaussian of sigma 1/sqrt(2) low-resolution
// pixel), edges clamped. The full-resolution upsampling (composite.frag) is then one tap.
uniform sampler2D u_image;   // the low-resolution lit image, bilinear filtering, clamp to edge

out vec4 f_color;

void main() {
    vec2 texel = 1.0 / vec2(textureSize(u_image, 0));
    vec2 uv = gl_FragCoord.xy * texel;
    vec2 h = 0.5 * texel;
    f_color = vec4(0.25 * (texture(u_image, uv + vec2(-h.x, -h.y)).rgb + texture(u_image, uv + vec2(h.x, -h.y)).rgb
                         + texture(u_image, uv + vec2(-h.x, h.y)).rgb + texture(u_image, uv + vec2(h.x, h.y)).rgb),
                   1.0);
}
