"""MAVLink 2 signing: with a key on the vehicle, unsigned or wrongly signed clients get nowhere."""
import hashlib

from sitl_mock.probe import Gcs, M, item

KEY = hashlib.sha256(b"ebtas test key").digest()
WRONG = hashlib.sha256(b"not the key").digest()
ITEMS = [item(16, 473977420, 85455940, 488.0, frame=0), item(22, z=10.0), item(21)]


def test_unsigned_and_wrongly_signed_clients_cannot_upload_or_arm(vehicle_and_gcs):
    v, signed = vehicle_and_gcs(gcs_key=KEY, signing_key=KEY)
    for key in (None, WRONG):
        intruder = Gcs(v.address, signing_key=key)
        try:
            intruder.target = 1
            for _ in range(3):
                intruder.heartbeat()
            assert intruder.upload(ITEMS, timeout=1.0) is None
            assert intruder.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=1.0) is None
        finally:
            intruder.close()
    assert not v.armed and v.missions.mission == ()
    assert v.link.signing_rejected > 10
    # the signed client can
    assert signed.upload(ITEMS) == M.MAV_MISSION_ACCEPTED
    assert signed.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert v.armed and len(v.missions.mission) == 3
    # and what the vehicle sends is signed with the key
    assert signed.conn.mav.signing.goodsig_count > 0
    assert v.link.signing_accepted > 0
