# Build of the exported DK-MPC controller: needs a C99 compiler and libm.
CC ?= cc
# Tuned for the machine that builds it, where the compiler takes -march=native (the step's vectors follow the
# target: AVX-512, AVX2 or the compiler's own; dkmpc_controller.c, "Panels"). For another target (a cross
# build, a CPU other than this one) give CFLAGS, e.g. make CFLAGS="-std=c99 -O3 -mcpu=cortex-a72".
TUNE = -march=native -ffp-contract=fast
NATIVE := $(shell $(CC) $(TUNE) -E -x c /dev/null >/dev/null 2>&1 && echo $(TUNE))
CFLAGS ?= -std=c99 -O3 $(NATIVE) -Wall
# DAQP's own build flags (as its Python package is compiled: the same arithmetic, no contraction), for the target
# the controller's CFLAGS name (-march, -mcpu, -mtune: the host by default; a cross build's CFLAGS carry theirs)
DAQP_ARCH = $(filter -march=% -mcpu=% -mtune=%,$(CFLAGS))
DAQP_FLAGS ?= -O3 $(DAQP_ARCH) -fassociative-math -fno-signed-zeros -fno-trapping-math
INC = -I. -Idaqp/include
DAQP_OBJ = $(patsubst daqp/src/%.c,daqp/src/%.o,$(wildcard daqp/src/*.c))
OBJ = dkmpc_controller.o dkmpc_data.o

all: libdkmpc.a example

daqp/src/%.o: daqp/src/%.c
	$(CC) -std=c99 $(DAQP_FLAGS) -fPIC -Idaqp/include -c $< -o $@

%.o: %.c dkmpc_params.h dkmpc_controller.h
	$(CC) $(CFLAGS) -fPIC $(INC) -c $< -o $@

libdkmpc.a: $(OBJ) $(DAQP_OBJ)
	ar rcs $@ $^

example: example.c libdkmpc.a
	$(CC) $(CFLAGS) $(INC) example.c libdkmpc.a -lm -o $@

# recorded steps from a file through the controller, on the target itself (a cross build: LDFLAGS=-static)
replay_main: replay_main.c libdkmpc.a
	$(CC) $(CFLAGS) $(INC) replay_main.c libdkmpc.a -lm $(LDFLAGS) -o $@

libdkmpc.so: $(OBJ) $(DAQP_OBJ)
	$(CC) -shared $^ -lm -o $@

# the replay driver of `dkmpc export --verify` (counts heap allocations through --wrap)
replay: libdkmpc_replay.so
libdkmpc_replay.so: dkmpc_replay.c $(OBJ) $(DAQP_OBJ)
	$(CC) $(CFLAGS) -fPIC $(INC) -shared dkmpc_replay.c $(OBJ) $(DAQP_OBJ) -lm \
		-Wl,--wrap=malloc,--wrap=calloc,--wrap=realloc -o $@

# the flags this build uses (`dkmpc export --verify` reports them)
flags:
	@echo $(CFLAGS)

clean:
	rm -f $(OBJ) $(DAQP_OBJ) libdkmpc.a libdkmpc.so libdkmpc_replay.so example replay_main

.PHONY: all clean replay flags
