<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of the cell's private domain (calib_rig.process.PRIVATE_ENVIRONMENTS['shm'] points
  FASTRTPS_DEFAULT_PROFILES_FILE here): the shared-memory transport only, as FASTDDS_BUILTIN_TRANSPORTS=SHM
  gives, with deeper queues, so a process the loaded machine leaves unscheduled for a second loses nothing.

  A best-effort sample is lost when its reader's listening port is full (one per process, shared by all its
  readers) or when its writer's segment has no room left while the readers' ports still refer to older
  samples. The defaults (512 descriptors, 512 KiB) hold ~0.25 s for the recorder, which reads every stream
  of the cell (~2000 messages/s with one sensor, ~7000 with four): a loaded CI run lost ~500 pairs
  from a bag so, in ~40 stretches, and the replay no longer equalled the live result.

  Measured with two processes, three 819.2 Hz Imu streams, the reader stopped (SIGSTOP) 0.4 s in every
  1.4 s: the defaults lost 11 % of the samples, these values none (up to 1.0 s stops; 1.5 s lost 4 %).
  test/bag/test_bag_recorder.py checks it on the recorder, stopped 1 s in every 2. The cost is memory: a
  process touches its whole segment (du: 8964 KiB of /dev/shm each, 540 KiB with the defaults), ~160 MB
  for the 18 processes of a four-sensor cell.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>cell_private_shm</transport_id>
        <type>SHM</type>
        <!-- 8 MiB: ~7000 buffered samples of a writer (~1.1 KiB each with the allocator's share) -->
        <segment_size>8388608</segment_size>
        <!-- 16384 descriptors: 2.3 s of the recorder's input with four sensors, 8 s with one -->
        <port_queue_capacity>16384</port_queue_capacity>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="cell_private_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>cell_private_shm</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
