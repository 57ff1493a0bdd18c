/*
 * rig_hal_posix.c -- rig_hal.h on a PC, to run the rig firmware without a board.
 *
 *   rig_firmware_host SERIAL_DEVICE      (a tty, e.g. a USB-serial adapter; raw 8N1)
 *   rig_firmware_host --pty              (a new pseudo-terminal; "PTY <path>" on stderr:
 *                                         open that path as the serial port)
 * The drive and the
 * sensor are bridged to a simulated wire on stdin/stdout, one line each way:
 *   firmware -> "D <mode> <value>\n"   drive; answer "A <applied current, A>\n"
 *   firmware -> "S\n"                  sense; answer "M <adc> <mm> <ohm> <applied A>\n"
 * (smampc.rig.HostFirmware serves these from a SimulatedRig). Without a bridge (stdin at EOF)
 * the drive is recorded and the sensor reads NaN. Not for a target.
 */
#define _XOPEN_SOURCE 700
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "rig_hal.h"
#include "rig_protocol.h"

#ifndef RIG_I_MAX
#define RIG_I_MAX 0.85
#endif

static struct {
  int fd;
  int bridge; /* stdin/stdout bridge alive */
  double applied;
  struct timespec t0;
} hal;

int rig_hal_init(int argc, char **argv) {
  struct termios tio;
  if (argc < 2) {
    fprintf(stderr, "usage: %s SERIAL_DEVICE | --pty\n", argv[0]);
    return 1;
  }
  if (strcmp(argv[1], "--pty") == 0) {
    hal.fd = posix_openpt(O_RDWR | O_NOCTTY);
    if (hal.fd < 0 || grantpt(hal.fd) != 0 || unlockpt(hal.fd) != 0 || ptsname(hal.fd) == NULL) {
      fprintf(stderr, "%s: cannot create a pty: %s\n", argv[0], strerror(errno));
      return 1;
    }
    fprintf(stderr, "PTY %s\n", ptsname(hal.fd));
    fflush(stderr);
  } else {
    hal.fd = open(argv[1], O_RDWR | O_NOCTTY);
  }
  if (hal.fd < 0) {
    fprintf(stderr, "%s: cannot open %s: %s\n", argv[0], argv[1], strerror(errno));
    return 1;
  }
  if (isatty(hal.fd) && tcgetattr(hal.fd, &tio) == 0) { /* raw 8N1, no echo, no line discipline */
    tio.c_iflag &= ~(tcflag_t)(IGNBRK | BRKINT | PARMRK | ISTRIP | INLCR | IGNCR | ICRNL | IXON);
    tio.c_oflag &= ~(tcflag_t)OPOST;
    tio.c_lflag &= ~(tcflag_t)(ECHO | ECHONL | ICANON | ISIG | IEXTEN);
    tio.c_cflag &= ~(tcflag_t)(CSIZE | PARENB);
    tio.c_cflag |= CS8;
    tio.c_cc[VMIN] = 0;
    tio.c_cc[VTIME] = 0;
    tcsetattr(hal.fd, TCSANOW, &tio);
  }
  hal.bridge = 1;
  setvbuf(stdout, NULL, _IOLBF, 0);
  clock_gettime(CLOCK_MONOTONIC, &hal.t0);
  return 0;
}

int rig_hal_read_byte(uint8_t *b) {
  struct pollfd p;
  ssize_t n;
  p.fd = hal.fd;
  p.events = POLLIN;
  p.revents = 0;
  if (poll(&p, 1, 1) <= 0) return 0; /* ~1 ms idle wait, no spinning */
  n = read(hal.fd, b, 1);
  if (n == 1) return 1;
  if (n < 0 && (errno == EAGAIN || errno == EINTR)) return 0;
  if (n < 0 && errno == EIO) { /* pty master: nobody holds the slave (yet, or any more) */
    struct timespec ms = {0, 1000000L};
    nanosleep(&ms, NULL);
    return 0;
  }
  return -1;
}

void rig_hal_write(const uint8_t *data, unsigned n) {
  while (n > 0) {
    ssize_t k = write(hal.fd, data, n);
    if (k <= 0) {
      if (k < 0 && (errno == EAGAIN || errno == EINTR)) continue;
      return;
    }
    data += k;
    n -= (unsigned)k;
  }
}

uint32_t rig_hal_time_us(void) {
  struct timespec t;
  long long us;
  clock_gettime(CLOCK_MONOTONIC, &t);
  us = (long long)(t.tv_sec - hal.t0.tv_sec) * 1000000LL + (t.tv_nsec - hal.t0.tv_nsec) / 1000;
  return (uint32_t)us;
}

static int bridge_line(char *buf, int size) {
  if (!hal.bridge) return 0;
  if (fgets(buf, size, stdin) == NULL) {
    hal.bridge = 0;
    return 0;
  }
  return 1;
}

double rig_hal_drive(int mode, double value) {
  char line[128];
  double a;
  hal.applied = (mode == 1) ? value * RIG_I_MAX : value;
  if (hal.bridge) {
    printf("D %d %.17g\n", mode, value);
    if (bridge_line(line, sizeof line) && sscanf(line, "A %lf", &a) == 1) hal.applied = a;
  }
  return hal.applied;
}

unsigned rig_hal_sense(uint16_t *adc, double *mm, double *ohm, double *applied) {
  char line[256];
  unsigned code;
  double y, r, a;
  *adc = 0;
  *mm = NAN;
  *ohm = NAN;
  *applied = hal.applied;
  if (!hal.bridge) return 0u;
  printf("S\n");
  if (!bridge_line(line, sizeof line) || sscanf(line, "M %u %lf %lf %lf", &code, &y, &r, &a) != 4)
    return 0u;
  *adc = (uint16_t)code;
  *mm = y;
  *ohm = r;
  *applied = a;
  return RIG_MF_ADC | RIG_MF_MM | (r == r ? RIG_MF_RESISTANCE : 0u);
}

double rig_hal_i_max(void) { return RIG_I_MAX; }
