/* A V4L2 capture device in user space, for the camera tests: preloaded into ffmpeg
 * (LD_PRELOAD), it answers the V4L2 ioctls on one path as a webcam driver would, so the bundled
 * ffmpeg's real v4l2 demuxer reads a camera on a machine that has none.
 *
 *   FAKE_V4L2_DEVICE   the path it serves (an existing file: ffmpeg opens it for real, the ioctls
 *                      on that descriptor are answered here)
 *   FAKE_V4L2_FORMAT   yuyv (default) or mjpeg: the one format the camera has
 *   FAKE_V4L2_FRAMES   its frames, played in a loop: raw YUYV 4:2:2 (ffmpeg -pix_fmt yuyv422 -f rawvideo),
 *                      or JPEGs one after another (ffmpeg -f mjpeg)
 *   FAKE_V4L2_SIZE     WxH of those frames, the one size the camera has
 *   FAKE_V4L2_FPS      the camera's frame rate (frames are delivered on its clock, as a sensor does)
 *   FAKE_V4L2_UNPLUG_AFTER  optional: after this many frames the camera is unplugged (the next
 *                      dequeue fails with ENODEV and the device path is removed, as udev does)
 *
 * The camera offers one format, so a request for another (-input_format) is refused the way a
 * driver refuses it: S_FMT answers with the format it has.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <linux/videodev2.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <time.h>
#include <unistd.h>

#define BUFFERS 4

static int camera_fd = -1;
static unsigned width, height, fps, unplug_after, delivered;
static unsigned char *frames;
static size_t frame_bytes, frame_count;  /* frame_bytes: a buffer's size, the most a frame takes */
static size_t *frame_starts, *frame_sizes;
static unsigned pixel_format = V4L2_PIX_FMT_YUYV;
static void *buffers[BUFFERS];
static int queued[BUFFERS];
static struct timespec started;
static int streaming;

static int fail(int error) {
    errno = error;
    return -1;
}

static int configured(void) {
    const char *size = getenv("FAKE_V4L2_SIZE"), *rate = getenv("FAKE_V4L2_FPS");
    const char *path = getenv("FAKE_V4L2_FRAMES"), *unplug = getenv("FAKE_V4L2_UNPLUG_AFTER");
    if (frames) return 1;
    if (!size || !rate || !path || sscanf(size, "%ux%u", &width, &height) != 2) return 0;
    fps = (unsigned)atoi(rate);
    unplug_after = unplug ? (unsigned)atoi(unplug) : 0;
    const char *format = getenv("FAKE_V4L2_FORMAT");
    if (format && strcmp(format, "mjpeg") == 0) pixel_format = V4L2_PIX_FMT_MJPEG;
    frame_bytes = (size_t)width * height * 2;  /* a YUYV frame; a JPEG of it is smaller */
    FILE *file = fopen(path, "rb");
    if (!file) return 0;
    fseek(file, 0, SEEK_END);
    size_t total = (size_t)ftell(file);
    fseek(file, 0, SEEK_SET);
    frames = malloc(total);
    size_t read = frames ? fread(frames, 1, total, file) : 0;
    fclose(file);
    if (read != total) return 0;
    frame_starts = calloc(total / 4 + 1, sizeof *frame_starts);
    frame_sizes = calloc(total / 4 + 1, sizeof *frame_sizes);
    if (pixel_format == V4L2_PIX_FMT_YUYV) {
        for (frame_count = 0; (frame_count + 1) * frame_bytes <= total; frame_count++) {
            frame_starts[frame_count] = frame_count * frame_bytes;
            frame_sizes[frame_count] = frame_bytes;
        }
    } else {  /* each JPEG starts with its SOI marker, FF D8 FF (FF is never unescaped in the data) */
        for (size_t at = 0; at + 2 < total; at++)
            if (frames[at] == 0xFF && frames[at + 1] == 0xD8 && frames[at + 2] == 0xFF) frame_starts[frame_count++] = at;
        for (size_t i = 0; i < frame_count; i++)
            frame_sizes[i] = (i + 1 < frame_count ? frame_starts[i + 1] : total) - frame_starts[i];
    }
    return frame_count > 0;
}

static int is_camera(const char *path) {
    const char *device = getenv("FAKE_V4L2_DEVICE");
    return device && path && strcmp(path, device) == 0;
}

static int opened(const char *path, int fd) {
    if (fd >= 0 && is_camera(path) && configured()) camera_fd = fd;
    return fd;
}

int open(const char *path, int flags, ...) {
    static int (*real)(const char *, int, ...);
    va_list args;
    va_start(args, flags);
    mode_t mode = (flags & O_CREAT) ? va_arg(args, mode_t) : 0;
    va_end(args);
    if (!real) real = dlsym(RTLD_NEXT, "open");
    return opened(path, real(path, flags, mode));
}

/* on 64-bit glibc the large-file calls are the same calls under a second name */
int open64(const char *path, int flags, ...) __attribute__((alias("open")));

int openat(int dir, const char *path, int flags, ...) {
    static int (*real)(int, const char *, int, ...);
    va_list args;
    va_start(args, flags);
    mode_t mode = (flags & O_CREAT) ? va_arg(args, mode_t) : 0;
    va_end(args);
    if (!real) real = dlsym(RTLD_NEXT, "openat");
    return opened(path, real(dir, path, flags, mode));
}

int close(int fd) {
    static int (*real)(int);
    if (!real) real = dlsym(RTLD_NEXT, "close");
    if (fd == camera_fd) camera_fd = -1;
    return real(fd);
}

void *mmap(void *address, size_t length, int protection, int flags, int fd, off_t offset) {
    static void *(*real)(void *, size_t, int, int, int, off_t);
    if (!real) real = dlsym(RTLD_NEXT, "mmap");
    if (fd >= 0 && fd == camera_fd) {
        size_t index = (size_t)offset / frame_bytes;
        if (index >= BUFFERS || length != frame_bytes) return (errno = EINVAL, MAP_FAILED);
        return buffers[index];
    }
    return real(address, length, protection, flags, fd, offset);
}

void *mmap64(void *address, size_t length, int protection, int flags, int fd, off_t offset)
    __attribute__((alias("mmap")));

int munmap(void *address, size_t length) {
    static int (*real)(void *, size_t);
    if (!real) real = dlsym(RTLD_NEXT, "munmap");
    for (int i = 0; i < BUFFERS; i++)
        if (address == buffers[i]) return 0;  /* the driver's buffers live as long as the process */
    return real(address, length);
}

static void set_format(struct v4l2_pix_format *format) {
    format->width = width;
    format->height = height;
    format->pixelformat = pixel_format;
    format->field = V4L2_FIELD_NONE;
    format->bytesperline = pixel_format == V4L2_PIX_FMT_YUYV ? width * 2 : 0;
    format->sizeimage = (unsigned)frame_bytes;
    format->colorspace = V4L2_COLORSPACE_SRGB;
}

/* Wait for the sensor's next frame, then fill a queued buffer with it. */
static int dequeue(struct v4l2_buffer *buffer) {
    if (unplug_after && delivered >= unplug_after) {
        unlink(getenv("FAKE_V4L2_DEVICE"));
        return fail(ENODEV);
    }
    int index = -1;
    for (int i = 0; i < BUFFERS && index < 0; i++)
        if (queued[i]) index = i;
    if (!streaming || index < 0) return fail(EINVAL);
    long long due_ns = (long long)delivered * 1000000000LL / fps;
    struct timespec now;
    clock_gettime(CLOCK_MONOTONIC, &now);
    long long elapsed_ns = (now.tv_sec - started.tv_sec) * 1000000000LL + (now.tv_nsec - started.tv_nsec);
    if (due_ns > elapsed_ns) {
        struct timespec wait = {(due_ns - elapsed_ns) / 1000000000LL, (due_ns - elapsed_ns) % 1000000000LL};
        nanosleep(&wait, NULL);
    }
    size_t frame = delivered % frame_count;
    memcpy(buffers[index], frames + frame_starts[frame], frame_sizes[frame]);
    queued[index] = 0;
    clock_gettime(CLOCK_MONOTONIC, &now);
    memset(buffer, 0, sizeof *buffer);
    buffer->type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    buffer->memory = V4L2_MEMORY_MMAP;
    buffer->index = (unsigned)index;
    buffer->bytesused = (unsigned)frame_sizes[frame];
    buffer->length = (unsigned)frame_bytes;
    buffer->sequence = delivered++;
    buffer->flags = V4L2_BUF_FLAG_MAPPED | V4L2_BUF_FLAG_DONE | V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC;
    buffer->field = V4L2_FIELD_NONE;
    buffer->timestamp.tv_sec = now.tv_sec;
    buffer->timestamp.tv_usec = now.tv_nsec / 1000;
    return 0;
}

static int camera_ioctl(unsigned long request, void *argument) {
    switch (request) {
    case VIDIOC_QUERYCAP: {
        struct v4l2_capability *capability = argument;
        memset(capability, 0, sizeof *capability);
        strcpy((char *)capability->driver, "lanetrack-fake");
        strcpy((char *)capability->card, "lanetrack test camera");
        strcpy((char *)capability->bus_info, "platform:lanetrack");
        capability->version = 0x060000;
        capability->device_caps = V4L2_CAP_VIDEO_CAPTURE | V4L2_CAP_STREAMING;
        capability->capabilities = capability->device_caps | V4L2_CAP_DEVICE_CAPS;
        return 0;
    }
    case VIDIOC_G_INPUT:
        *(int *)argument = 0;
        return 0;
    case VIDIOC_S_INPUT:
        return *(int *)argument == 0 ? 0 : fail(EINVAL);
    case VIDIOC_ENUMINPUT: {
        struct v4l2_input *input = argument;
        if (input->index != 0) return fail(EINVAL);
        memset(input, 0, sizeof *input);
        strcpy((char *)input->name, "Camera 1");
        input->type = V4L2_INPUT_TYPE_CAMERA;
        return 0;
    }
    case VIDIOC_ENUM_FMT: {
        struct v4l2_fmtdesc *description = argument;
        if (description->index != 0) return fail(EINVAL);
        int compressed = pixel_format == V4L2_PIX_FMT_MJPEG;
        description->flags = compressed ? V4L2_FMT_FLAG_COMPRESSED : 0;
        description->pixelformat = pixel_format;
        strcpy((char *)description->description, compressed ? "Motion-JPEG" : "YUYV 4:2:2");
        return 0;
    }
    case VIDIOC_ENUM_FRAMESIZES: {
        struct v4l2_frmsizeenum *sizes = argument;
        if (sizes->index != 0 || sizes->pixel_format != pixel_format) return fail(EINVAL);
        sizes->type = V4L2_FRMSIZE_TYPE_DISCRETE;
        sizes->discrete.width = width;
        sizes->discrete.height = height;
        return 0;
    }
    case VIDIOC_G_FMT:
    case VIDIOC_S_FMT:
    case VIDIOC_TRY_FMT: {
        struct v4l2_format *format = argument;
        if (format->type != V4L2_BUF_TYPE_VIDEO_CAPTURE) return fail(EINVAL);
        set_format(&format->fmt.pix);
        return 0;
    }
    case VIDIOC_G_PARM:
    case VIDIOC_S_PARM: {
        struct v4l2_streamparm *parameters = argument;
        if (parameters->type != V4L2_BUF_TYPE_VIDEO_CAPTURE) return fail(EINVAL);
        memset(&parameters->parm.capture, 0, sizeof parameters->parm.capture);
        parameters->parm.capture.capability = V4L2_CAP_TIMEPERFRAME;
        parameters->parm.capture.timeperframe.numerator = 1;
        parameters->parm.capture.timeperframe.denominator = fps;
        return 0;
    }
    case VIDIOC_REQBUFS: {
        struct v4l2_requestbuffers *request_buffers = argument;
        if (request_buffers->memory != V4L2_MEMORY_MMAP) return fail(EINVAL);
        request_buffers->count = BUFFERS;
        for (int i = 0; i < BUFFERS; i++)
            if (!buffers[i]) buffers[i] = calloc(1, frame_bytes);
        return 0;
    }
    case VIDIOC_QUERYBUF: {
        struct v4l2_buffer *buffer = argument;
        if (buffer->index >= BUFFERS) return fail(EINVAL);
        buffer->length = (unsigned)frame_bytes;
        buffer->m.offset = buffer->index * (unsigned)frame_bytes;
        buffer->flags = V4L2_BUF_FLAG_MAPPED;
        return 0;
    }
    case VIDIOC_QBUF: {
        struct v4l2_buffer *buffer = argument;
        if (buffer->index >= BUFFERS) return fail(EINVAL);
        queued[buffer->index] = 1;
        return 0;
    }
    case VIDIOC_DQBUF:
        return dequeue(argument);
    case VIDIOC_STREAMON:
        streaming = 1;
        clock_gettime(CLOCK_MONOTONIC, &started);
        return 0;
    case VIDIOC_STREAMOFF:
        streaming = 0;
        return 0;
    default:  /* standards, controls, crop: a webcam has none of them */
        return fail(ENOTTY);
    }
}

int ioctl(int fd, unsigned long request, ...) {
    static int (*real)(int, unsigned long, ...);
    va_list args;
    va_start(args, request);
    void *argument = va_arg(args, void *);
    va_end(args);
    if (!real) real = dlsym(RTLD_NEXT, "ioctl");
    if (fd >= 0 && fd == camera_fd) return camera_ioctl(request, argument);
    return real(fd, request, argument);
}
