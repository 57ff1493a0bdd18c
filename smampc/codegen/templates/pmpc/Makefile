# Makefile -- build the generated physics-model MPC (written by smampc codegen --controller pmpc).
#
#   make            the static library libpmpc.a and the trace replay program pmpc_replay
#   make shared     libpmpc.so as well (position-independent code, in its own objects)
#   make clean
#
# The controller is one translation unit: pmpc.c includes pmpc_core.c (CasADi's C of the
# controller's functions) and pmpc_config.h (the tuning). Keep -ffast-math and FMA
# contraction off: the double build gives Python's commands to the bit only then.
#
# CFLAGS (default -O2) may be set on the command line; the flags the controller needs are
# in PMPC_CFLAGS and always added.
CC      ?= cc
AR      ?= ar
CFLAGS  ?= -O2
PMPC_CFLAGS = -std=c99 -Wall -Wextra -pedantic -ffp-contract=off
LDLIBS  = -lm

HEADERS = pmpc.h pmpc_config.h
SOURCES = pmpc.c pmpc_core.c

all: libpmpc.a pmpc_replay

pmpc.o: $(SOURCES) $(HEADERS)
	$(CC) $(CFLAGS) $(PMPC_CFLAGS) -c -o $@ pmpc.c

libpmpc.a: pmpc.o
	$(AR) rcs $@ pmpc.o

pmpc_replay: pmpc_replay.c libpmpc.a pmpc.h
	$(CC) $(CFLAGS) $(PMPC_CFLAGS) -o $@ pmpc_replay.c libpmpc.a $(LDLIBS)

shared: libpmpc.so

pmpc.pic.o: $(SOURCES) $(HEADERS)
	$(CC) $(CFLAGS) $(PMPC_CFLAGS) -fPIC -c -o $@ pmpc.c

libpmpc.so: pmpc.pic.o
	$(CC) -shared -o $@ pmpc.pic.o $(LDLIBS)

clean:
	rm -f pmpc.o pmpc.pic.o libpmpc.a libpmpc.so pmpc_replay

.PHONY: all shared clean
